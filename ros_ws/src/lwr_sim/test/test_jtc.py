"""joint_trajectory_controller semantics (lwr_sim.jtc): refusals with their error codes,
JTC's spline rule per segment, tolerances and the delayed arm."""

import math

import numpy as np
import pytest

from lwr_sim import jtc
from lwr_sim.kinematics import JOINT_NAMES, READY, LwrKinematics

NOMINAL = LwrKinematics.nominal()
LIMITS = jtc.JointLimits(tuple(JOINT_NAMES), NOMINAL.lower, NOMINAL.upper, NOMINAL.velocity_limits)
NAMES = list(JOINT_NAMES)
REST = np.zeros(7)


def point(t, dq_deg=0.0, **fields):
    return jtc.GoalPoint(t, (READY + np.radians(dq_deg)).tolist(), **fields)


def refusal(names=NAMES, points=(), **kwargs) -> jtc.TrajectoryGoalError:
    with pytest.raises(jtc.TrajectoryGoalError) as info:
        jtc.validate(names, list(points), LIMITS, READY, REST, **kwargs)
    return info.value


def test_error_codes_are_follow_joint_trajectorys():
    assert (jtc.SUCCESSFUL, jtc.INVALID_GOAL, jtc.INVALID_JOINTS, jtc.OLD_HEADER_TIMESTAMP,
            jtc.PATH_TOLERANCE_VIOLATED, jtc.GOAL_TOLERANCE_VIOLATED) == (0, -1, -2, -3, -4, -5)


@pytest.mark.parametrize("names, words", [
    (NAMES[:6], "missing joints ['lwr_joint_7']"),
    ([*NAMES[:6], "lbr_A7"], "unknown joints ['lbr_A7']"),
    ([*NAMES, "lwr_joint_1"], "repeats"),
])
def test_unknown_missing_or_repeated_joints_are_invalid_joints(names, words):
    error = refusal(names, [jtc.GoalPoint(1.0, [0.0] * len(names))])
    assert error.code == jtc.INVALID_JOINTS and words in str(error)


@pytest.mark.parametrize("points, words", [
    ([], "empty trajectory"),
    ([point(1.0), point(1.0, 1.0)], "not strictly increasing: points[0] at 1.0 s, points[1] at 1.0 s"),
    ([point(2.0), point(1.0, 1.0)], "not strictly increasing"),
    ([point(math.nan)], "time_from_start holds NaN"),
    ([jtc.GoalPoint(1.0, [*READY[:6], math.inf])], "points[0].positions holds NaN or inf"),
    ([jtc.GoalPoint(1.0, READY[:6].tolist())], "points[0].positions has 6 values for 7 joints"),
    ([point(1.0, velocities=[0.0] * 3)], "points[0].velocities has 3 values"),
    ([point(1.0, effort=[0.0] * 7)], "effort"),
    ([point(1.0, 5.0, velocities=[0.1] * 7)], "last point's velocities are not zero"),
    ([point(0.0, 5.0)], "the arm cannot jump"),
])
def test_malformed_goals_are_invalid_goal(points, words):
    error = refusal(points=points)
    assert error.code == jtc.INVALID_GOAL and words in str(error), str(error)


def test_beyond_the_position_limits_is_invalid_goal():
    target = READY.copy()
    target[0] = LIMITS.upper[0] + 0.01
    error = refusal(points=[jtc.GoalPoint(60.0, target.tolist())])
    assert error.code == jtc.INVALID_GOAL
    assert "lwr_joint_1 reaches" in str(error) and "beyond its limits [-170.0, 170.0] deg" in str(error)


def test_beyond_the_velocity_limits_is_invalid_goal():
    # Linear over 0.1 s: 20 deg -> 3.49 rad/s, above joint 4's 128 deg/s = 2.23 rad/s.
    error = refusal(points=[point(1.0), jtc.GoalPoint(1.1, (READY + np.radians([0, 0, 0, 20, 0, 0, 0])).tolist())])
    assert error.code == jtc.INVALID_GOAL
    assert "lwr_joint_4 needs 3.491 rad/s between points[0] and points[1]" in str(error), str(error)
    jtc.validate(NAMES, [point(1.0), point(1.2, [0, 0, 0, 20, 0, 0, 0])], LIMITS, READY, REST)  # 1.75 rad/s: fine


def test_a_stamped_trajectory_that_ended_is_old_header_timestamp():
    error = refusal(points=[point(1.0, 1.0)], start_stamp_s=100.0, now_s=102.0)
    assert error.code == jtc.OLD_HEADER_TIMESTAMP and "ends 1.000 s before now" in str(error)
    jtc.validate(NAMES, [point(1.0, 1.0)], LIMITS, READY, REST, start_stamp_s=100.0, now_s=100.5)


def test_goal_joint_order_is_mapped_to_the_controllers():
    order = NAMES[::-1]
    target = READY + np.radians(np.arange(1, 8))
    spline = jtc.validate(order, [jtc.GoalPoint(2.0, target[::-1].tolist())], LIMITS, READY, REST)
    np.testing.assert_allclose(spline.sample(2.0)[0], target, atol=0)


def test_positions_only_is_linear_from_the_current_state():
    spline = jtc.validate(NAMES, [point(1.0, 2.0), point(3.0, -2.0)], LIMITS, READY, REST)
    q, qd, qdd = spline.sample(2.0)  # midway between the points
    np.testing.assert_allclose(q, READY, atol=1e-12)
    np.testing.assert_allclose(qd, np.radians(-2.0), atol=1e-12)
    np.testing.assert_allclose(qdd, 0.0, atol=1e-12)
    np.testing.assert_allclose(spline.sample(0.5)[0], READY + np.radians(1.0), atol=1e-12)
    np.testing.assert_allclose(spline.sample(10.0)[0], READY + np.radians(-2.0), atol=0)  # holds the last


def test_velocities_give_cubic_hermite_segments():
    v = np.radians(3.0)
    spline = jtc.validate(NAMES, [point(1.0, 1.0, velocities=[v] * 7), point(2.0, 2.0, velocities=[0.0] * 7)],
                          LIMITS, READY, REST)
    for t, expect_v in ((1.0, v), (2.0, 0.0)):  # velocities met at the knots
        q, qd, _ = spline.sample(t - 1e-9)
        np.testing.assert_allclose(qd, expect_v, atol=1e-6)
    # Hermite midpoint: (q_a + q_b) / 2 + (v_a - v_b) T / 8.
    q, _, _ = spline.sample(1.5)
    np.testing.assert_allclose(q, READY + np.radians(1.5) + v / 8.0, atol=1e-12)


def test_accelerations_give_quintic_segments():
    a = np.radians(10.0)
    spline = jtc.validate(NAMES, [point(1.0, 1.0, velocities=[0.1] * 7, accelerations=[a] * 7),
                                  point(2.0, 2.0, velocities=[0.0] * 7, accelerations=[0.0] * 7)],
                          LIMITS, READY, REST)
    _, qd, qdd = spline.sample(1.0 - 1e-9)
    np.testing.assert_allclose(qd, 0.1, atol=1e-6)
    np.testing.assert_allclose(qdd, a, atol=1e-5)
    _, qd, qdd = spline.sample(2.0 - 1e-9)
    np.testing.assert_allclose([qd, qdd], 0.0, atol=1e-5)


def tolerances(path=0.0, goal=0.0, goal_time=0.0):
    return jtc.Tolerances(np.full((7, 3), [path, 0, 0]), np.full((7, 3), [goal, 0.01, 0]), goal_time)


def test_tolerances_resolve_as_jointtolerance_says():
    resolved = jtc.resolve_tolerances(tolerances(path=0.1, goal=0.2), NAMES, [("lwr_joint_2", 0.05, 0.0, 0.0)],
                                      [("lwr_joint_3", -1.0, 0.0, 0.0)], 0.5)
    assert resolved.path[1, 0] == 0.05 and resolved.path[0, 0] == 0.1  # replaced, kept
    assert resolved.goal[2, 0] == 0.0 and resolved.goal[2, 1] == 0.01  # erased, kept
    assert resolved.goal_time_s == 0.5
    with pytest.raises(jtc.TrajectoryGoalError, match="a tolerance is > 0") as info:
        jtc.resolve_tolerances(tolerances(), NAMES, [("lwr_joint_1", -0.5, 0.0, 0.0)], [], 0.0)
    assert info.value.code == jtc.INVALID_GOAL
    with pytest.raises(jtc.TrajectoryGoalError, match="unknown joint 'lbr_A1'") as info:
        jtc.resolve_tolerances(tolerances(), NAMES, [], [("lbr_A1", 0.1, 0.0, 0.0)], 0.0)
    assert info.value.code == jtc.INVALID_JOINTS


def error_of(position=0.0, joint=1):
    error = np.zeros((7, 3))
    error[joint, 0] = position
    return error


def test_path_tolerance_violated_while_moving():
    verdict = jtc.check_tolerances(0.5, 1.0, error_of(0.02), tolerances(path=0.01), NAMES)
    assert verdict.code == jtc.PATH_TOLERANCE_VIOLATED
    assert "lwr_joint_2 position error 0.02 beyond tolerance 0.01" in verdict.message
    assert jtc.check_tolerances(0.5, 1.0, error_of(0.005), tolerances(path=0.01), NAMES) is None
    assert jtc.check_tolerances(0.5, 1.0, error_of(0.02), tolerances(path=0.0), NAMES) is None  # unchecked


def test_goal_tolerance_waits_for_goal_time_then_is_violated():
    tol = tolerances(goal=0.001, goal_time=0.1)
    assert jtc.check_tolerances(1.05, 1.0, error_of(0.01), tol, NAMES) is None  # within goal_time
    verdict = jtc.check_tolerances(1.2, 1.0, error_of(0.01), tol, NAMES)
    assert verdict.code == jtc.GOAL_TOLERANCE_VIOLATED and "exceeding by 0.200000 seconds" in verdict.message
    assert jtc.check_tolerances(1.2, 1.0, error_of(0.0005), tol, NAMES).code == jtc.SUCCESSFUL
    assert jtc.check_tolerances(50.0, 1.0, error_of(0.01), tolerances(goal=0.001), NAMES) is None  # goal_time 0


def test_the_arm_follows_the_setpoint_late_and_ends_on_the_last_point():
    spline = jtc.validate(NAMES, [point(1.0, 4.0), point(2.0, 8.0)], LIMITS, READY, REST)
    motion = jtc.TrackedMotion(spline, delay_s=0.01, time_scale=0.5)
    np.testing.assert_allclose(motion.actual(1.5)[0], motion.desired(1.49)[0], atol=1e-12)
    error = motion.desired(0.5)[0] - motion.actual(0.5)[0]
    np.testing.assert_allclose(error, np.radians(4.0) * 0.01, atol=1e-12)  # velocity x delay
    assert motion.duration == pytest.approx((2.0 + 0.01) * 0.5)
    q, qd, _ = motion.sample(0.25)  # wall 0.25 s = trajectory 0.5 s; velocity per wall second
    np.testing.assert_allclose(qd, np.radians(4.0) / 0.5, atol=1e-12)
    np.testing.assert_allclose(motion.sample(motion.duration)[0], READY + np.radians(8.0), atol=0)
    assert motion.phase(motion.duration)[0] == 1.0
