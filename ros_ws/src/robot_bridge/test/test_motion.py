"""Motion timing, the timed quintic path, goal duration checks, joint states and controller
failures (no ROS)."""

import math

import numpy as np
import pytest

from robot_bridge.motion import (
    MAX_POINTS,
    MIN_POINTS,
    MotionError,
    controller_failure,
    duration_problem,
    joints_from_state,
    motion_duration,
    quintic_path,
)

Q0 = np.array([0.0, -0.5, 0.2, 1.4, 0.0, -1.2, 0.3])
Q1 = np.array([0.3, -0.2, 0.1, 1.0, 0.5, -1.0, -0.4])
LIMITS = np.array([1.9, 1.9, 2.2, 2.2, 3.5, 3.2, 3.2])


def test_the_duration_keeps_the_peak_joint_speed_at_the_scaled_limit():
    duration = motion_duration(Q0, Q1, LIMITS, 0.2)
    path = quintic_path(Q0, Q1, duration)
    peak = np.max(np.abs(path.velocities) / (0.2 * LIMITS))
    assert 0.98 < peak <= 1.0 + 1e-12  # sampled near the middle, where the quintic peaks
    assert motion_duration(Q0, Q1, LIMITS, 0.2, min_duration=100.0) == 100.0
    assert motion_duration(Q0, Q0, LIMITS, 0.2) == 0.0
    with pytest.raises(MotionError, match="must be > 0"):
        motion_duration(Q0, Q1, LIMITS, 0.0)


def test_the_path_is_the_quintic_from_start_to_goal_at_rest():
    path = quintic_path(Q0, Q1, 3.0)
    assert len(path.times) == 60 and path.duration == pytest.approx(3.0)
    assert np.all(np.diff(path.times) > 0.0) and path.times[0] > 0.0
    np.testing.assert_allclose(path.positions[-1], Q1, atol=1e-15)
    np.testing.assert_allclose(path.velocities[-1], 0.0, atol=1e-15)
    np.testing.assert_allclose(path.accelerations[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(path.positions[29], (Q0 + Q1) / 2, atol=1e-12)  # s(1/2) = 1/2
    # Velocities and accelerations are the derivatives of the positions (a dense path, central differences).
    dense = quintic_path(Q0, Q1, 10.0)
    dt = dense.times[1] - dense.times[0]
    np.testing.assert_allclose((dense.positions[2:] - dense.positions[:-2]) / (2 * dt), dense.velocities[1:-1],
                               atol=1e-4)  # 0.25 % of the peaks: dt^2 / 6 of the next derivative
    np.testing.assert_allclose((dense.velocities[2:] - dense.velocities[:-2]) / (2 * dt),
                               dense.accelerations[1:-1], atol=1e-4)
    assert len(quintic_path(Q0, Q1, 0.01).times) == MIN_POINTS
    assert len(quintic_path(Q0, Q1, 1000.0).times) == MAX_POINTS
    with pytest.raises(MotionError, match="duration must be finite and > 0"):
        quintic_path(Q0, Q1, math.nan)
    with pytest.raises(MotionError, match="joint vectors of one length"):
        quintic_path(Q0, Q1[:6], 1.0)


@pytest.mark.parametrize("scale, time_scale, motion_s, limit, expected", [
    (0.0, 0.01, 3.0, 3600.0, ""),
    (2.0, 0.01, 3.0, 3600.0, ""),
    (-1.0, 1.0, 3.0, 3600.0, "duration_scale must be finite and >= 0"),
    (math.nan, 1.0, 3.0, 3600.0, "duration_scale must be finite and >= 0"),
    (1e-5, 1.0, 3.0, 3600.0, "below the smallest time scale"),
    (0.0, 100.0, 40.0, 3600.0, "time_scale 100 makes this motion last 4e+03 s"),
    (10.0, 1.0, 40.0, 100.0, "duration_scale 10 makes this motion last 400 s"),
])
def test_goal_durations(scale, time_scale, motion_s, limit, expected):
    problem = duration_problem(scale, time_scale, motion_s, limit)
    assert (expected in problem) if expected else problem == ""


def test_joint_states_are_read_by_name():
    names = ["finger", "b", "a"]
    np.testing.assert_array_equal(joints_from_state(names, [9.0, 2.0, 1.0], ("a", "b")), [1.0, 2.0])
    with pytest.raises(MotionError, match="lacks c"):
        joints_from_state(names, [9.0, 2.0, 1.0], ("a", "c"))
    with pytest.raises(MotionError, match="3 names but 2 positions"):
        joints_from_state(names, [9.0, 2.0], ("a",))
    with pytest.raises(MotionError, match="non-finite"):
        joints_from_state(names, [9.0, math.inf, 1.0], ("a", "b"))


def test_a_controller_failure_names_the_controller_the_code_and_its_reason():
    message = controller_failure("/lbr/jtc/follow_joint_trajectory", -4, "lbr_A2 off the path by 0.2 rad")
    assert message == ("robot failed: controller /lbr/jtc/follow_joint_trajectory ended the trajectory "
                       "PATH_TOLERANCE_VIOLATED: lbr_A2 off the path by 0.2 rad")
    assert "error code -9: no reason given" in controller_failure("/x", -9, "")
