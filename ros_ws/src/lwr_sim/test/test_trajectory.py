"""Unit tests of the quintic joint trajectory, its velocity-limited duration and the limits of
a goal's duration_scale."""

import math

import numpy as np
import pytest

from lwr_sim.trajectory import (
    MAX_MOTION_DURATION_S,
    MIN_TIME_SCALE,
    PEAK_VELOCITY_FACTOR,
    QuinticTrajectory,
    duration_scale_problem,
    motion_duration,
    scaled_duration_problem,
)


def test_quintic_is_rest_to_rest_and_synchronised():
    q0, q1 = np.zeros(7), np.linspace(-1.0, 1.0, 7)
    traj = QuinticTrajectory(q0, q1, 2.0)
    for t, expected in ((-1.0, q0), (0.0, q0), (2.0, q1), (5.0, q1)):
        q, qd, qdd = traj.sample(t)
        np.testing.assert_allclose(q, expected)
        np.testing.assert_allclose(qd, 0.0, atol=1e-15)
        np.testing.assert_allclose(qdd, 0.0, atol=1e-15)
    q_mid, qd_mid, qdd_mid = traj.sample(1.0)
    np.testing.assert_allclose(q_mid, (q0 + q1) / 2)
    np.testing.assert_allclose(qd_mid, PEAK_VELOCITY_FACTOR * (q1 - q0) / 2.0)
    np.testing.assert_allclose(qdd_mid, 0.0, atol=1e-12)
    # All joints move in step: the same phase for every joint, monotonic in time.
    times = np.linspace(0, 2, 201)
    phases = [traj.phase(t)[0] for t in times]
    assert np.all(np.diff(phases) >= 0)
    assert traj.progress(0.5) == pytest.approx(0.25)


def test_derivatives_match_finite_differences():
    traj = QuinticTrajectory(np.zeros(2), np.array([1.0, -2.0]), 1.5)
    eps = 1e-6
    for t in (0.2, 0.7, 1.3):
        q_a, qd_a, _ = traj.sample(t - eps)
        q_b, qd_b, _ = traj.sample(t + eps)
        _, qd, qdd = traj.sample(t)
        np.testing.assert_allclose((q_b - q_a) / (2 * eps), qd, rtol=1e-6)
        np.testing.assert_allclose((qd_b - qd_a) / (2 * eps), qdd, rtol=1e-5, atol=1e-8)


def test_duration_follows_the_velocity_limits():
    limits = np.full(7, 2.0)
    q1 = np.zeros(7)
    q1[3] = 1.0
    duration = motion_duration(np.zeros(7), q1, limits, velocity_scaling=0.5)
    assert duration == pytest.approx(PEAK_VELOCITY_FACTOR * 1.0 / 1.0)
    traj = QuinticTrajectory(np.zeros(7), q1, duration)
    peak = max(np.max(np.abs(traj.sample(t)[1])) for t in np.linspace(0, duration, 1001))
    assert peak <= 0.5 * 2.0 + 1e-9
    assert motion_duration(np.zeros(7), q1 * 1e-3, limits, 0.5, min_duration=3.0) == 3.0
    with pytest.raises(ValueError):
        motion_duration(np.zeros(7), q1, limits, velocity_scaling=0.0)
    with pytest.raises(ValueError):
        QuinticTrajectory(np.zeros(7), q1, -1.0)
    zero = QuinticTrajectory(np.zeros(7), q1, 0.0)
    np.testing.assert_allclose(zero.sample(0.0)[0], q1)


def test_phase_of_a_very_long_motion_does_not_overflow():
    """``duration ** 2`` raised OverflowError for durations above ~1e154 s (it wedged the
    node's state thread); the phase of any finite duration is finite."""
    traj = QuinticTrajectory(np.zeros(7), np.ones(7), 3e300)
    s, ds, dds = traj.phase(1.0)
    assert s == 0.0 and ds == 0.0 and dds == 0.0
    q, qd, qdd = traj.sample(1.0)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(qdd))


def test_duration_scale_limits():
    assert duration_scale_problem(0.0, 3.0) == ""  # the node's own time_scale
    assert duration_scale_problem(MIN_TIME_SCALE, 3.0) == ""
    assert duration_scale_problem(1200.0, 3.0) == ""  # 3 s stretched to exactly an hour
    for bad in (-1.0, math.nan, math.inf):
        assert "finite and >= 0" in duration_scale_problem(bad, 3.0)
    assert "below the smallest time scale 0.0001" in duration_scale_problem(1e-300, 3.0)
    for huge in (1e300, 1e6, 1201.0):
        message = duration_scale_problem(huge, 3.0)
        assert message.startswith(f"duration_scale {huge:g} makes even the shortest motion (3 s) last")
        assert "limit of 3600 s" in message
    assert duration_scale_problem(1e300, 0.0) == ""  # nothing to stretch: the motion's own check decides
    assert "limit of 60 s" in scaled_duration_problem(0.5, 121.0, 60.0, "time_scale")
    assert scaled_duration_problem(0.5, 120.0, 60.0, "time_scale") == ""
    assert MAX_MOTION_DURATION_S == 3600.0
