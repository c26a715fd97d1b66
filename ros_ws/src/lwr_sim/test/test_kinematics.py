"""Unit tests of lwr_sim.kinematics: the URDF against the published figures, FK against an
independent DH implementation, IK round trips and failures, and the true robot's errors."""

import math

import numpy as np
import pytest

from lwr_sim import kinematics as kin
from targeting_core import se3

# Standard DH table of the LWR 4+ (KUKA LWR 4+ specification: 310.5 / 400 / 390 / 78 mm).
DH_D = (0.3105, 0.0, 0.40, 0.0, 0.39, 0.0, 0.078)
DH_ALPHA_DEG = (90.0, -90.0, -90.0, 90.0, 90.0, -90.0, 0.0)


def dh_forward(q, joints=7):
    """Flange pose (or frame ``joints``) by the standard DH convention: Rz(theta) Tz(d) Tx(a)
    Rx(alpha) per joint."""
    pose = np.eye(4)
    for theta, d, alpha in list(zip(q, DH_D, np.radians(DH_ALPHA_DEG), strict=True))[:joints]:
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        pose = pose @ np.array([[ct, -st * ca, st * sa, 0.0],
                                [st, ct * ca, -ct * sa, 0.0],
                                [0.0, sa, ca, d],
                                [0.0, 0.0, 0.0, 1.0]])
    return pose


@pytest.fixture(scope="module")
def nominal():
    return kin.LwrKinematics.nominal()


@pytest.fixture(scope="module")
def true_robot():
    return kin.LwrKinematics.with_errors(seed=7)


def test_urdf_matches_the_published_joint_data(nominal):
    assert nominal.joint_names == tuple(f"lwr_joint_{i}" for i in range(1, 8))
    np.testing.assert_allclose(np.degrees(nominal.upper), [170, 120, 170, 120, 170, 120, 170])
    np.testing.assert_allclose(np.degrees(nominal.lower), [-170, -120, -170, -120, -170, -120, -170])
    np.testing.assert_allclose(np.degrees(nominal.velocity_limits), [110, 110, 128, 128, 204, 184, 184])
    assert nominal.urdf_path.name == "lwr4plus.urdf" and nominal.urdf_path.is_file()
    assert nominal.is_nominal
    np.testing.assert_allclose(nominal.reach_m[1], 0.79)


def test_forward_kinematics_matches_an_independent_dh_model(nominal):
    rng = np.random.default_rng(1)
    qs = rng.uniform(nominal.lower, nominal.upper, (200, 7))
    batch = nominal.forward(qs)
    for q, pose in zip(qs, batch, strict=True):
        np.testing.assert_allclose(pose, dh_forward(q), atol=1e-12)
    np.testing.assert_allclose(nominal.forward(qs[0]), batch[0])
    # Straight up at zero: the flange 310.5 + 400 + 390 + 78 mm above the base.
    np.testing.assert_allclose(nominal.forward(np.zeros(7)), se3.translation_pose([0, 0, 1.1785]), atol=1e-12)


def test_jacobian_matches_finite_differences(nominal):
    q = kin.READY + 0.1
    jac = nominal.jacobian(q)
    eps = 1e-7
    base = nominal.forward(q)
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = eps
        moved = nominal.forward(q + dq)
        np.testing.assert_allclose((moved[:3, 3] - base[:3, 3]) / eps, jac[:3, j], atol=1e-6)
        omega = se3.so3_log(moved[:3, :3] @ base[:3, :3].T) / eps
        np.testing.assert_allclose(omega, jac[3:, j], atol=1e-6)


def test_ready_pose_is_the_documented_scene_pose(nominal):
    np.testing.assert_allclose(nominal.forward(kin.READY), kin.READY_BASE_T_TCP, atol=1e-7)
    position = kin.READY_BASE_T_TCP[:3, 3]
    assert np.linalg.norm(position - [0.55, 0.0, 0.45]) < 1e-3
    assert kin.READY_BASE_T_TCP[2, 2] == pytest.approx(-1.0)  # flange z straight down
    assert np.degrees(nominal.limit_margin(kin.READY)).min() >= 20.0
    # Elbow up: the elbow (DH frame 3) lies above the straight shoulder-wrist line.
    shoulder, elbow, wrist = (dh_forward(kin.READY, n)[:3, 3] for n in (1, 3, 5))
    along = (elbow[0] - shoulder[0]) / (wrist[0] - shoulder[0])
    assert elbow[2] > shoulder[2] + along * (wrist[2] - shoulder[2]) + 0.1


def _check_solution(model, result, target):
    assert result.success, result.reason
    assert model.within_limits(result.q)
    position_mm, angle_deg = kin.pose_difference(model.forward(result.q), target)
    assert position_mm < 1e-3 and math.radians(angle_deg) < 1e-6  # < 1e-6 m and 1e-6 rad
    return position_mm, angle_deg


def test_ik_round_trips_over_random_reachable_poses(nominal):
    """1000 poses of random configurations over the whole joint space, solved from READY."""
    rng = np.random.default_rng(2)
    margin = np.radians(2.0)
    qs = rng.uniform(nominal.lower + margin, nominal.upper - margin, (1000, 7))
    targets = nominal.forward(qs)
    successes = 0
    for target in targets:
        result = nominal.inverse(target, kin.READY)
        if result.success:
            _check_solution(nominal, result, target)
            successes += 1
    assert successes / len(targets) >= 0.995


def test_ik_in_the_calibration_workspace_is_warm_started_and_keeps_the_posture(nominal):
    """Calibration-like poses (+-100 mm, +-30 deg around READY) and small targeting corrections."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        offset = se3.make_pose(se3.so3_exp(rng.uniform(-1, 1, 3) * math.radians(30) / math.sqrt(3)),
                               rng.uniform(-0.1, 0.1, 3))
        target = kin.READY_BASE_T_TCP @ offset
        result = nominal.inverse(target, kin.READY)
        _check_solution(nominal, result, target)
        assert result.reason == "reached"  # no restart was needed
        correction = se3.make_pose(se3.so3_exp(rng.normal(0, 1e-3, 3)), rng.normal(0, 1e-3, 3))
        corrected = nominal.inverse(target @ correction, result.q)
        _check_solution(nominal, corrected, target @ correction)
        assert np.max(np.abs(corrected.q - result.q)) < math.radians(1.0)  # no posture jump
        assert corrected.iterations <= 6


def test_ik_reports_unreachable_joint_limit_and_invalid_targets(nominal):
    far = se3.translation_pose([1.2, 0.0, 0.5]) @ kin.READY_BASE_T_TCP
    far[:3, 3] = [1.2, 0.0, 0.5]
    result = nominal.inverse(far, kin.READY)
    assert not result.success and result.status == kin.IkStatus.UNREACHABLE
    assert "out of reach" in result.reason

    close = kin.READY_BASE_T_TCP.copy()
    close[:3, 3] = [0.05, 0.0, 0.40]  # wrist centre next to the shoulder
    result = nominal.inverse(close, kin.READY)
    assert not result.success and result.status == kin.IkStatus.JOINT_LIMITS
    assert "elbow limit" in result.reason

    # Reachable, but not with every joint kept 100 deg inside its limits.
    result = nominal.inverse(kin.READY_BASE_T_TCP, kin.READY, limit_margin_deg=100.0)
    assert not result.success and result.status == kin.IkStatus.JOINT_LIMITS
    assert "at its limit" in result.reason and "residual" in result.reason
    assert result.translation_residual_mm > 1.0

    nan_target = kin.READY_BASE_T_TCP.copy()
    nan_target[0, 3] = np.nan
    result = nominal.inverse(nan_target, kin.READY)
    assert result.status == kin.IkStatus.INVALID and "NaN" in result.reason
    sheared = kin.READY_BASE_T_TCP.copy()
    sheared[0, 1] = 0.3
    result = nominal.inverse(sheared, kin.READY)
    assert result.status == kin.IkStatus.INVALID and "rigid" in result.reason
    with pytest.raises(ValueError):
        nominal.inverse(kin.READY_BASE_T_TCP, np.zeros(6))


def test_reach_reports_margin_residual_and_reason(nominal):
    ready = nominal.reach(kin.READY_BASE_T_TCP, kin.READY, limit_margin_deg=1.0)
    assert ready.reachable and ready.message == "" and ready.residual_mm < 1e-3
    # READY is documented as at least 37 deg from every limit.
    expected = math.degrees(np.min(nominal.limit_margin(kin.READY)))
    assert ready.joint_margin_deg == pytest.approx(expected, abs=0.5) and ready.joint_margin_deg > 36.99

    far = kin.READY_BASE_T_TCP.copy()
    far[:3, 3] = [1e300, 0.0, 0.5]
    result = nominal.reach(far, kin.READY)
    assert not result.reachable and math.isnan(result.joint_margin_deg) and "out of reach" in result.message
    strict = nominal.reach(kin.READY_BASE_T_TCP, kin.READY, limit_margin_deg=100.0)
    assert not strict.reachable and "joint_limits" in strict.message and strict.residual_mm > 1.0
    nan_target = kin.READY_BASE_T_TCP.copy()
    nan_target[1, 3] = np.nan
    result = nominal.reach(nan_target, kin.READY)
    assert not result.reachable and "invalid" in result.message and "NaN" in result.message


def test_true_robot_errors_match_the_configured_magnitudes(nominal, true_robot):
    """Medians over an independent workspace sample (not the one the errors were sized on)."""
    errors = true_robot.errors
    assert errors.median_position_error_mm == pytest.approx(1.18, abs=1e-3)
    assert errors.median_orientation_error_deg == pytest.approx(0.95, abs=1e-3)
    poses = kin.sample_workspace_poses(300, seed=99)
    qs = np.array([nominal.inverse(pose).q for pose in poses])
    position_mm, angle_deg = kin.pose_difference(nominal.forward(qs), true_robot.forward(qs))
    assert np.median(position_mm) == pytest.approx(1.18, rel=0.15)
    assert np.median(angle_deg) == pytest.approx(0.95, rel=0.1)
    assert position_mm.min() > 0.1  # inaccurate everywhere, not only on average
    described = errors.describe()
    assert described["seed"] == 7 and len(described["joint_offsets_deg"]) == 7


def test_error_seeds_and_a_perfect_robot(nominal):
    a, b = kin.sample_kinematic_errors(seed=1), kin.sample_kinematic_errors(seed=1)
    c = kin.sample_kinematic_errors(seed=2)
    np.testing.assert_array_equal(a.joint_offsets, b.joint_offsets)
    assert not np.allclose(a.joint_offsets, c.joint_offsets)
    doubled = kin.sample_kinematic_errors(seed=1, position_mm=2.36, orientation_deg=1.9)
    assert doubled.median_position_error_mm == pytest.approx(2.36, abs=1e-3)
    perfect = kin.LwrKinematics.with_errors(seed=5, position_mm=0.0, orientation_deg=0.0)
    assert perfect.is_nominal
    q = kin.READY + 0.2
    np.testing.assert_allclose(perfect.forward(q), nominal.forward(q), atol=1e-15)
    with pytest.raises(ValueError, match="larger position error"):
        kin.sample_kinematic_errors(seed=1, position_mm=0.01, orientation_deg=5.0)
    with pytest.raises(ValueError):
        kin.sample_kinematic_errors(seed=1, position_mm=-1.0)


def test_ik_on_the_true_model_and_the_error_it_hides(nominal, true_robot):
    """What the robot believes vs where it is: nominal IK, true FK differs by ~1 mm."""
    result = nominal.inverse(kin.READY_BASE_T_TCP, kin.READY)
    position_mm, angle_deg = kin.pose_difference(true_robot.forward(result.q), kin.READY_BASE_T_TCP)
    assert 0.1 < position_mm < 5.0 and 0.1 < angle_deg < 3.0
    true_solution = true_robot.inverse(kin.READY_BASE_T_TCP, result.q)
    _check_solution(true_robot, true_solution, kin.READY_BASE_T_TCP)


def test_repeatability_scatter_has_the_configured_size(true_robot):
    rng = np.random.default_rng(4)
    base = true_robot.forward(kin.READY)
    moves = np.array([true_robot.forward(kin.READY + true_robot.repeatability_offset(kin.READY, 0.05, rng))
                      for _ in range(400)])
    displacement_mm = (moves[:, :3, 3] - base[:3, 3]) * 1e3
    np.testing.assert_allclose(displacement_mm.std(axis=0), 0.05 / 3, rtol=0.2)
    assert np.abs(displacement_mm).max() < 0.1
    np.testing.assert_array_equal(true_robot.repeatability_offset(kin.READY, 0.0, rng), np.zeros(7))


def test_workspace_sample_stays_in_the_scene_box():
    poses = kin.sample_workspace_poses(500, seed=1)
    assert np.all(se3.is_rigid(poses))
    assert poses[:, 0, 3].min() >= 0.45 and poses[:, 0, 3].max() <= 0.65
    assert np.abs(poses[:, 1, 3]).max() <= 0.15
    tilt = np.degrees(np.arccos(-poses[:, 2, 2]))
    assert tilt.max() <= 20.0 + 1e-9


def test_default_urdf_path_is_the_installed_one():
    path = kin.default_urdf_path()
    assert path.is_file() and path.parent.name == "urdf"
    assert "DH" in path.read_text()  # the file cites its kinematic source
