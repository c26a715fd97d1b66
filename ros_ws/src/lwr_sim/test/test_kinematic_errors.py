"""The sizing of the true robot's kinematic errors (lwr_sim.kinematic_errors) on a toy model:
a flange whose position error is its mounting translation plus the rotation's effect over a
0.3 m lever, so the medians are known in closed form."""

import math

import numpy as np
import pytest

from lwr_sim.kinematic_errors import KinematicErrors, check_magnitudes, pose_difference, scaled_errors

LEVER_M = 0.3


def toy_median_errors(errors: KinematicErrors) -> tuple[float, float]:
    rotation = np.linalg.norm(errors.tcp_placement_twist[3:]) + np.linalg.norm(errors.joint_offsets)
    position_m = np.linalg.norm(errors.tcp_placement_twist[:3]) + LEVER_M * rotation
    return float(position_m * 1e3), math.degrees(rotation)


def test_errors_are_scaled_to_the_requested_medians():
    errors = scaled_errors(7, 5.0, 0.5, toy_median_errors)  # 0.5 deg alone moves the flange 2.6 mm
    position_mm, orientation_deg = toy_median_errors(errors)
    assert position_mm == pytest.approx(5.0, abs=1e-5) and orientation_deg == pytest.approx(0.5, rel=1e-9)
    assert (errors.median_position_error_mm, errors.median_orientation_error_deg) == (position_mm, orientation_deg)
    assert errors.seed == 7 and not errors.is_zero
    again = scaled_errors(7, 5.0, 0.5, toy_median_errors)
    np.testing.assert_array_equal(again.joint_offsets, errors.joint_offsets)
    other = scaled_errors(8, 5.0, 0.5, toy_median_errors)
    assert not np.allclose(other.joint_offsets, errors.joint_offsets)


def test_a_position_error_alone_leaves_the_rotation_perfect():
    errors = scaled_errors(3, 1.0, 0.0, toy_median_errors)
    assert not np.any(errors.joint_offsets) and not np.any(errors.tcp_placement_twist[3:])
    assert toy_median_errors(errors)[0] == pytest.approx(1.0, abs=1e-5)


def test_a_rotation_too_large_for_the_position_is_refused():
    with pytest.raises(ValueError, match=r"orientation error 1.0 deg alone moves the flange by \d+\.\d{3} mm"):
        scaled_errors(7, 1.0, 1.0, toy_median_errors)  # 1 deg over 0.3 m is 5.2 mm


@pytest.mark.parametrize("position_mm, orientation_deg, words", [
    (-1.0, 0.0, "finite and >= 0"), (1.0, math.inf, "finite and >= 0"), (math.nan, 0.1, "finite and >= 0"),
    (0.0, 0.5, "without any position error"),
])
def test_unrealisable_magnitudes_are_refused(position_mm, orientation_deg, words):
    with pytest.raises(ValueError, match=words):
        check_magnitudes(position_mm, orientation_deg)


def test_realisable_magnitudes_pass():
    for position_mm, orientation_deg in ((0.0, 0.0), (1.18, 0.95), (2.0, 0.0)):
        check_magnitudes(position_mm, orientation_deg)


def test_pose_difference_is_position_mm_and_angle_deg():
    a_T_b = np.eye(4)
    a_T_c = np.eye(4)
    a_T_c[:3, 3] = [0.003, 0.004, 0.0]
    a_T_c[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]  # 90 deg about z
    position_mm, angle_deg = pose_difference(np.stack([a_T_b, a_T_b]), np.stack([a_T_c, a_T_b]))
    np.testing.assert_allclose(position_mm, [5.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(angle_deg, [90.0, 0.0], atol=1e-9)
