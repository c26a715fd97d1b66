"""Tests of the batch simulator targeting_core.sweep.simulate (docs/design.md §4 "Python API without ROS")."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from targeting_core import law, se3, sweep


def reference_case(base_T_tcp0, loc_T_target, n_pose, tol_mm=0.8, tol_deg=0.05, max_iter=100, gain=1.0):
    """Per-case eq. (8) with scipy rotations: B_{j+1} = B_j (N R_j N^-1)^k, R_j = B_j^-1 T."""
    def split(pose):
        return Rotation.from_matrix(pose[:3, :3]), pose[:3, 3].copy()

    b_rot, b_t = split(base_T_tcp0)
    t_rot, t_t = split(loc_T_target)
    n_rot, n_t = split(n_pose)
    for j in range(max_iter + 1):
        r_rot = b_rot.inv() * t_rot
        r_t = b_rot.inv().apply(t_t - b_t)
        if np.linalg.norm(r_t) < tol_mm and np.degrees(r_rot.magnitude()) < tol_deg:
            return j
        if j == max_iter:
            return -1
        c_rot = n_rot * r_rot * n_rot.inv()
        c_t = n_t + n_rot.apply(r_t) - c_rot.apply(n_t)
        if gain != 1.0:
            # fractional screw: exp(k log C) through the rotation vector and the SE(3) log
            twist = se3.se3_log(se3.make_pose(c_rot.as_matrix(), c_t)) * gain
            c_pose = se3.se3_exp(twist)
            c_rot, c_t = split(c_pose)
        b_t = b_t + b_rot.apply(c_t)
        b_rot = b_rot * c_rot


def calibration_error(n_theta_deg, axis=(1.0, 1.0, 1.0)):
    """The paper's N: a rotation by ``n_theta_deg`` about ``axis`` (default the trisectrix)."""
    return law.inject_calibration_error(np.eye(4), n_theta_deg, axis)


def random_cases(rng, n, n_max_deg=65.0, n_translation_mm=0.0):
    def poses(count, max_deg, scale):
        rotation = se3.axis_angle_rotation(rng.normal(size=(count, 3)), np.radians(rng.uniform(0, max_deg, count)))
        return se3.make_pose(rotation, rng.normal(size=(count, 3)) * scale)
    base_T_tcp0 = poses(n, 180, 300.0)
    loc_T_target = base_T_tcp0 @ poses(n, 60, 100.0)
    n_pose = poses(n, n_max_deg, 0.0)
    n_pose[:, :3, 3] = rng.normal(size=(n, 3)) * n_translation_mm
    return base_T_tcp0, loc_T_target, n_pose


@pytest.mark.parametrize("n, gain, n_max_deg, n_translation_mm",
                         [(200, 1.0, 65.0, 0.0), (40, 0.6, 85.0, 0.0), (40, 1.0, 65.0, 20.0)])
def test_agrees_case_for_case_with_a_reference(n, gain, n_max_deg, n_translation_mm):
    """A few hundred random cases (random axes for N, B_0 and T) against per-case scipy code."""
    rng = np.random.default_rng(n + int(gain * 10) + int(n_translation_mm))
    base_T_tcp0, loc_T_target, n_pose = random_cases(rng, n, n_max_deg, n_translation_mm)
    got = sweep.simulate(base_T_tcp0, loc_T_target, n_pose, gain=gain, chunk_size=37)
    expected = np.array([reference_case(base_T_tcp0[i], loc_T_target[i], n_pose[i], gain=gain) for i in range(n)])
    assert np.array_equal(got, expected)
    assert np.any(got == -1) and np.any(got > 10)  # the cases span both outcomes


def test_matches_the_production_law_with_a_true_calibration():
    """With X != I the engine equals iterating law.next_base_T_tcp (mm units, X_hat = X N)."""
    rng = np.random.default_rng(7)
    base_T_tcp0, loc_T_target, n_pose = random_cases(rng, 12, n_max_deg=50.0)
    tcp_T_tool = se3.make_pose(se3.axis_angle_rotation([1, 2, 3], 2.0), [-85.0, 30.0, 45.0])
    got = sweep.simulate(base_T_tcp0, loc_T_target, n_pose, tcp_T_tool=tcp_T_tool, gain=0.9)
    for i in range(12):
        base_T_tcp, x_hat = base_T_tcp0[i], tcp_T_tool @ n_pose[i]
        for j in range(101):
            residual = se3.inverse(base_T_tcp @ tcp_T_tool) @ loc_T_target[i]
            if law.within_tolerance(residual, 0.8, 0.05, length_unit_m=False):
                break
            if j < 100:
                base_T_tcp = law.next_base_T_tcp(base_T_tcp, x_hat, residual, 0.9)
        assert got[i] == (j if law.within_tolerance(residual, 0.8, 0.05, length_unit_m=False) else -1)
    # and X only changes the start residual: same counts as X = I from B_0 X
    assert np.array_equal(got, sweep.simulate(base_T_tcp0 @ tcp_T_tool, loc_T_target, n_pose, gain=0.9))


def test_pure_translations_converge_in_one_move():
    rng = np.random.default_rng(8)
    n_pose = se3.translation_pose(rng.normal(size=(30, 3)) * 50.0)  # eq. (7): N a pure translation
    residual = se3.translation_pose(rng.normal(size=(30, 3)) * 100.0)
    assert np.all(sweep.simulate(np.eye(4), residual, n_pose) == 1)
    # a rotating residual: the first move removes the rotation exactly, the second the rest
    general = residual @ se3.make_pose(se3.axis_angle_rotation(rng.normal(size=(30, 3)), 0.7))
    assert np.all(sweep.simulate(np.eye(4), general, n_pose) <= 2)


def test_rotations_about_the_axis_of_n_commute_and_converge_in_one_move():
    residual = calibration_error(np.linspace(1, 60, 12))   # rotations about N's own axis
    assert np.all(sweep.simulate(np.eye(4), residual, calibration_error(55.0)) == 1)


def test_iterations_follow_the_linearised_theory():
    rng = np.random.default_rng(9)
    n = 200
    n_theta = rng.uniform(5, 57, n)
    n_pose = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=(n, 3)), np.radians(n_theta)))
    small = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=(n, 3)), np.radians(rng.uniform(0.5, 2.0, n))),
                          rng.normal(size=(n, 3)) * 3.0)
    simulated = sweep.simulate(np.eye(4), small, n_pose)
    theory = law.linear_iterations(small, n_pose)
    assert np.all(simulated > 0)
    assert np.max(np.abs(simulated - theory)) <= 1
    # beyond the limit the perpendicular error grows: never converges
    beyond = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=(n, 3)), np.radians(rng.uniform(62, 120, n))))
    assert np.all(sweep.simulate(np.eye(4), small, beyond) == -1)
    # the rotation error shrinks by 2 sin(N/2) per move, so counts grow as N^theta -> 60
    counts = sweep.simulate(np.eye(4), small[0], calibration_error(np.arange(10, 60, 5.0), rng.normal(size=3)))
    assert np.all(np.diff(counts) >= 0) and counts[-1] > 3 * counts[0]


def test_broadcasting_chunking_and_start_conditions():
    rng = np.random.default_rng(10)
    base_T_tcp0, loc_T_target, _ = random_cases(rng, 6)
    n_pose = calibration_error(np.array([0.0, 20.0, 50.0, 70.0]))
    grid = sweep.simulate(base_T_tcp0[None], loc_T_target[None], n_pose[:, None])
    assert grid.shape == (4, 6) and grid.dtype.kind == "i"
    for i in range(4):
        assert np.array_equal(grid[i], sweep.simulate(base_T_tcp0, loc_T_target, n_pose[i]))
    assert np.array_equal(grid, sweep.simulate(base_T_tcp0[None], loc_T_target[None], n_pose[:, None],
                                               chunk_size=5, workers=2))
    assert np.all(grid[0] == 1)                     # N = I: the first move is exact
    assert np.all(grid[3] == -1)                    # beyond 60 deg
    single = sweep.simulate(np.eye(4), np.eye(4), n_pose[2])
    assert single.shape == () and single == 0       # already within tolerance: 0 moves
    assert sweep.simulate(np.eye(4), se3.translation_pose([5.0, 0, 0]), n_pose[2], max_iter=0) == -1
    per_case_gain = sweep.simulate(base_T_tcp0, loc_T_target, n_pose[2], gain=np.array([1, 1, 1, 0.5, 0.5, 0.5]))
    assert np.array_equal(per_case_gain[:3], grid[2, :3])
    assert np.array_equal(per_case_gain[3:], sweep.simulate(base_T_tcp0[3:], loc_T_target[3:], n_pose[2], gain=0.5))


def test_noise_is_seeded_and_reported():
    rng = np.random.default_rng(11)
    base_T_tcp0, loc_T_target, n_pose = random_cases(rng, 300, n_max_deg=40.0)
    kwargs = dict(noise_mm=0.02, noise_deg=0.02, seed=5, return_details=True)
    first = sweep.simulate(base_T_tcp0, loc_T_target, n_pose, **kwargs)
    again = sweep.simulate(base_T_tcp0, loc_T_target, n_pose, **kwargs)
    other = sweep.simulate(base_T_tcp0, loc_T_target, n_pose, **{**kwargs, "seed": 6})
    assert np.array_equal(first.iterations, again.iterations)
    assert not np.array_equal(first.iterations, other.iterations)
    clean = sweep.simulate(base_T_tcp0, loc_T_target, n_pose, return_details=True)
    ok = clean.iterations >= 0
    assert np.all(clean.translation_error_mm[ok] < 0.8) and np.all(clean.rotation_error_deg[ok] < 0.05)
    assert np.all(clean.translation_error_mm[~ok] >= 0.0)
    # with noise the loop stops on the measurement: the true error may exceed the tolerance a little
    noisy_ok = first.iterations >= 0
    assert noisy_ok.mean() > 0.9
    assert np.median(first.rotation_error_deg[noisy_ok]) < 0.05
    assert np.max(first.rotation_error_deg[noisy_ok]) < 0.05 + 6 * 0.02 * np.sqrt(3)
    zero = sweep.simulate(base_T_tcp0, loc_T_target, n_pose, noise_mm=0.0, noise_deg=0.0, seed=1)
    assert np.array_equal(zero, clean.iterations)


def test_rejects_bad_input():
    with pytest.raises(se3.PoseError):
        sweep.simulate(np.eye(4) * 2.0, np.eye(4), np.eye(4))
    nan_pose = np.eye(4)
    nan_pose[0, 3] = np.nan
    with pytest.raises(se3.PoseError, match="NaN"):
        sweep.simulate(np.eye(4), nan_pose, np.eye(4))
    with pytest.raises(se3.PoseError, match="shape"):
        sweep.simulate(np.eye(3), np.eye(4), np.eye(4))
    with pytest.raises(ValueError, match="gain"):
        sweep.simulate(np.eye(4), np.eye(4), np.eye(4), gain=1.5)
    with pytest.raises(ValueError, match="tol_mm"):
        sweep.simulate(np.eye(4), np.eye(4), np.eye(4), tol_mm=-1)
    with pytest.raises(ValueError, match="max_iter"):
        sweep.simulate(np.eye(4), np.eye(4), np.eye(4), max_iter=2.5)
    for bad_law in ("nope", "default"):  # LAW_DEFAULT is the node's parameter, not a law the engine runs
        with pytest.raises(ValueError, match="law"):
            sweep.simulate(np.eye(4), np.eye(4), np.eye(4), law=bad_law)
    with pytest.raises(ValueError, match="estimator"):
        sweep.simulate(np.eye(4), np.eye(4), np.eye(4), law="adaptive", estimator="nope")
