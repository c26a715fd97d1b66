"""Unit tests of targeting_core.law (the targeting law shared by /targeting and the sweep)."""

import numpy as np
import pytest

from targeting_core import law, se3, sweep


def random_pose(rng, max_deg=90.0, scale=0.1):
    axis = rng.normal(size=3)
    return se3.make_pose(se3.axis_angle_rotation(axis, np.radians(rng.uniform(0, max_deg))),
                         rng.normal(size=3) * scale)


def test_correction_is_conjugated_residual_and_its_power():
    rng = np.random.default_rng(0)
    x_hat, residual = random_pose(rng), random_pose(rng, 40)
    assert np.allclose(law.correction(x_hat, residual), x_hat @ residual @ se3.inverse(x_hat))
    # (X R X^-1)^k = X R^k X^-1: scaling the screw commutes with re-expressing it.
    assert np.allclose(law.correction(x_hat, residual, 0.3), x_hat @ se3.power(residual, 0.3) @ se3.inverse(x_hat),
                       atol=1e-12)


def test_exact_calibration_reaches_the_target_in_one_move():
    rng = np.random.default_rng(1)
    tcp_T_tool = random_pose(rng, 120)
    base_T_tcp = random_pose(rng, 180, 0.5)
    loc_T_target = base_T_tcp @ tcp_T_tool @ random_pose(rng, 30, 0.05)  # localizer = base
    tool_T_target = se3.inverse(base_T_tcp @ tcp_T_tool) @ loc_T_target
    assert not law.within_tolerance(tool_T_target, 0.8, 0.05)
    base_T_tcp_next = law.next_base_T_tcp(base_T_tcp, tcp_T_tool, tool_T_target)
    assert law.within_tolerance(se3.inverse(base_T_tcp_next @ tcp_T_tool) @ loc_T_target, 1e-6, 1e-6)
    assert se3.is_rigid(base_T_tcp_next, atol=1e-12)


def test_within_tolerance_is_strict_and_unit_aware():
    just_inside = se3.translation_pose([0.0, 0.0, 0.0007999])
    at_limit = se3.translation_pose([0.0, 0.0, 0.0008])
    assert law.within_tolerance(just_inside, 0.8, 0.05)
    assert not law.within_tolerance(at_limit, 0.8, 0.05)  # 0.8 mm is not below 0.8 mm
    rotated = se3.make_pose(se3.axis_angle_rotation([0, 0, 1], np.radians(0.06)))
    assert not law.within_tolerance(rotated, 0.8, 0.05)
    assert law.within_tolerance(rotated, 0.8, 0.07)
    # millimetre poses (the paper's simulation units)
    assert law.within_tolerance(se3.translation_pose([0.5, 0, 0]), 0.8, 0.05, length_unit_m=False)
    assert not law.within_tolerance(se3.translation_pose([0.5, 0, 0]), 0.8, 0.05)  # 500 mm in metres
    batch = law.within_tolerance(np.stack([just_inside, rotated]), 0.8, 0.05)
    assert batch.tolist() == [True, False]


def test_clamp_correction_keeps_both_limits_and_the_screw():
    rng = np.random.default_rng(2)
    moves = np.stack([random_pose(rng, 60, 0.2) for _ in range(20)])
    clamped, was = law.clamp_correction(moves, 30.0, 5.0)
    length_mm, angle_deg = se3.distance_mm_deg(clamped)
    orig_mm, orig_deg = se3.distance_mm_deg(moves)
    assert np.all(length_mm <= 30.0 + 1e-6) and np.all(angle_deg <= 5.0 + 1e-9)
    assert np.array_equal(was, (orig_mm > 30.0) | (orig_deg > 5.0))
    assert np.any(was)
    # Same screw, scaled: the twists are parallel with a factor in (0, 1].
    xi, xi0 = se3.se3_log(clamped), se3.se3_log(moves)
    factor = np.linalg.norm(xi, axis=1) / np.linalg.norm(xi0, axis=1)
    assert np.allclose(xi, xi0 * factor[:, None], atol=1e-9)
    assert np.all((factor > 0) & (factor <= 1 + 1e-12))
    # At least one limit is active for each clamped move (largest admissible scale).
    active = np.isclose(length_mm, 30.0, atol=1e-6) | np.isclose(angle_deg, 5.0, atol=1e-6)
    assert np.all(active[was])
    small = se3.translation_pose([0.001, 0, 0])
    out, flag = law.clamp_correction(small, 30.0, 5.0)
    assert not flag and np.array_equal(out, small)
    with pytest.raises(ValueError):
        law.clamp_correction(small, 0.0, 5.0)


def test_inject_calibration_error_rotates_about_the_trisectrix():
    rng = np.random.default_rng(3)
    tcp_T_tool = random_pose(rng, 90)
    x_hat = law.inject_calibration_error(tcp_T_tool, 40.0)
    n_pose = se3.inverse(tcp_T_tool) @ x_hat
    rotvec = se3.so3_log(n_pose[:3, :3])
    assert np.isclose(np.degrees(np.linalg.norm(rotvec)), 40.0)
    assert np.allclose(rotvec / np.linalg.norm(rotvec), law.TRISECTRIX)
    assert np.allclose(n_pose[:3, 3], 0.0)


def test_spectral_radius_and_limit():
    theta = np.radians(np.linspace(0, 120, 25))
    assert np.allclose(law.spectral_radius(theta), 2 * np.sin(theta / 2))
    assert np.isclose(law.convergence_limit_deg(1.0), 60.0)
    for k in (0.3, 0.5, 0.9):
        limit = law.convergence_limit_deg(k)
        assert law.spectral_radius(np.radians(limit - 0.1), k) < 1 < law.spectral_radius(np.radians(limit + 0.1), k)
    with pytest.raises(ValueError):
        law.spectral_radius(0.1, 1.5)
    with pytest.raises(ValueError):
        law.correction(np.eye(4), np.eye(4), 0.0)


def test_linear_theory_is_exact_for_pure_translations():
    rng = np.random.default_rng(4)
    residual = se3.translation_pose(rng.normal(size=(50, 3)) * 60.0)  # mm
    n_theta = rng.uniform(0, 59, 50)
    n_pose = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=(50, 3)), np.radians(n_theta)))
    expected = law.linear_iterations(residual, n_pose)
    simulated = sweep.simulate(np.eye(4), residual, n_pose)
    assert np.array_equal(expected, simulated)
    # k < 1 too, and the general 6x6 path agrees with the closed form.
    expected_k = law.linear_iterations(residual, n_pose, gain=0.7)
    assert np.array_equal(expected_k, sweep.simulate(np.eye(4), residual, n_pose, gain=0.7))
    shifted = n_pose.copy()
    shifted[:, :3, 3] = 1e-300
    assert np.array_equal(law.linear_iterations(residual, shifted), expected)
