"""The TRE model: the FWM formula against the covariance, the Jacobian by finite differences,
the norm quantiles against closed forms and independent integrals, and the error bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from registration import solvers, synthetic, tre
from registration.solvers import RegistrationError
from targeting_core import se3


def _fiducials(seed=0, count=7):
    return synthetic.head_fiducials(np.random.default_rng(seed), count)


@pytest.mark.parametrize("seed", range(4))
def test_the_covariance_trace_is_the_fwm_prediction_squared(seed):
    fiducials = _fiducials(seed, 6 + seed)
    points = np.vstack([synthetic.head_targets_mm(), np.random.default_rng(seed).normal(size=(20, 3)) * 60.0])
    cov = tre.tre_covariance_mm2(fiducials, 0.35, points)
    assert np.allclose(np.trace(cov, axis1=-2, axis2=-1), tre.predicted_tre_mm(fiducials, 0.35, points) ** 2,
                       rtol=1e-12)


def test_at_the_centroid_the_tre_is_the_fle_over_root_n():
    fiducials = _fiducials(1, 9)
    assert tre.predicted_tre_mm(fiducials, 0.4, fiducials.mean(axis=0)) == pytest.approx(0.4 / 3.0)
    assert np.allclose(tre.tre_covariance_mm2(fiducials, 0.4, fiducials.mean(axis=0)), 0.4 ** 2 / 27 * np.eye(3))


def test_the_prediction_grows_away_from_the_fiducials_and_with_the_fle():
    fiducials = _fiducials(2)
    top, bottom = np.array([0.0, 0.0, 80.0]), np.array([0.0, 0.0, -80.0])
    assert tre.predicted_tre_mm(fiducials, 0.3, bottom) > tre.predicted_tre_mm(fiducials, 0.3, top)
    assert tre.predicted_tre_mm(fiducials, 0.6, top) == pytest.approx(2.0 * tre.predicted_tre_mm(fiducials, 0.3, top))
    assert tre.predicted_tre_mm(fiducials, 0.3, np.zeros((2, 4, 3))).shape == (2, 4)


def test_the_jacobian_matches_finite_differences_of_the_registration():
    """Sophus style: perturb every fiducial's image and patient places by small errors, register,
    and compare the TRE at a point with the linear map of tre_jacobian (errors 1e-4 mm: the
    second-order remainder is ~1e-10 mm)."""
    rng = np.random.default_rng(3)
    fiducials = _fiducials(3, 8)
    patient_T_image = synthetic.random_pose(rng)
    point = np.array([10.0, -30.0, -40.0])
    jac = tre.tre_jacobian(fiducials, point)
    for _ in range(5):
        u, v = rng.normal(size=(2, 8, 3)) * 1e-4
        patient = se3.transform_points(patient_T_image, fiducials)
        estimate, _ = solvers.register_paired_points(fiducials + u, patient + v)
        error = se3.transform_points(se3.inverse(patient_T_image) @ estimate, point[None])[0] - point
        w = v @ patient_T_image[:3, :3] - u                                      # R^T v_i - u_i
        linear = np.einsum("aib,ib->a", jac, w)
        assert np.linalg.norm(error - linear) < 1e-3 * np.linalg.norm(linear)


def test_the_covariance_is_the_jacobian_times_the_fle():
    fiducials, point = _fiducials(4, 6), np.array([30.0, 20.0, -10.0])
    jac = tre.tre_jacobian(fiducials, point).reshape(3, -1)
    assert np.allclose(0.3 ** 2 / 3 * jac @ jac.T, tre.tre_covariance_mm2(fiducials, 0.3, point), rtol=1e-10)


# ------------------------------------------------------------------------------ norm quantiles

def _pdf(z):
    return math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)


def _reference_cdf(bound, eigenvalues):
    """P(Σ λ_j z_j² <= b²) from the exact conditional CDFs, without the module's angle integral:
    adaptive quadrature over the z of the smaller eigenvalue of two, and 100-point Gauss-Legendre
    over the z of the smallest of three (outermost the smallest: smooth integrands)."""
    lam = sorted(eigenvalues)

    def two(s, small, large):  # P(small z_1² + large z_2² <= s)
        if s <= 0.0:
            return 0.0
        return integrate.quad(lambda z: 2 * _pdf(z) * math.erf(math.sqrt(max(s - small * z * z, 0.0) / large / 2.0)),
                              0.0, min(math.sqrt(s / small), 12.0), epsabs=1e-13, epsrel=1e-12)[0]

    q = bound * bound
    if len(lam) == 2:
        return two(q, *lam)
    nodes, weights = np.polynomial.legendre.leggauss(100)
    top = min(math.sqrt(q / lam[0]), 12.0)
    z, w = 0.5 * top * (nodes + 1.0), 0.5 * top * weights
    return float(sum(wi * 2 * _pdf(zi) * two(q - lam[0] * zi * zi, lam[1], lam[2])
                     for zi, wi in zip(z, w, strict=True)))


@pytest.mark.parametrize("eigenvalues", [(1.0, 0.3, 0.05), (2.0, 1.0, 1e-3), (1.0, 1e-4), (0.7, 0.2)])
def test_quantiles_invert_an_independent_cdf(eigenvalues):
    rotation = se3.so3_exp(np.array([0.3, -0.5, 0.8]))[:len(eigenvalues), :len(eigenvalues)]
    basis, _ = np.linalg.qr(rotation)
    cov = basis @ np.diag(eigenvalues) @ basis.T
    for confidence in (0.5, 0.95, 0.999):
        bound = float(tre.norm_quantile(cov, confidence))
        assert _reference_cdf(bound, eigenvalues) == pytest.approx(confidence, abs=1e-8)


@pytest.mark.parametrize("eigenvalues", [(0.05, 0.3, 1.0), (0.0, 0.2, 1.0), (1e-6, 1e-6, 1.0), (0.5, 0.5, 0.5)])
def test_the_cdf_density_matches_finite_differences(eigenvalues):
    """The derived dP/db (Newton's slope) against central differences of P (h = 1e-5: error ~1e-10)."""
    eig = np.array([eigenvalues])
    for b in (0.5, 1.5, 2.5, 3.5):
        _, density = tre._cdf_and_density(np.array([b]), eig)
        upper, _ = tre._cdf_and_density(np.array([b + 1e-5]), eig)
        lower, _ = tre._cdf_and_density(np.array([b - 1e-5]), eig)
        assert density[0] == pytest.approx((upper[0] - lower[0]) / 2e-5, rel=1e-6, abs=1e-9)


def test_quantiles_of_the_closed_form_cases():
    assert tre.norm_quantile(np.eye(3) * 4.0) == pytest.approx(2.0 * math.sqrt(stats.chi2.ppf(0.95, 3)), rel=1e-10)
    assert tre.norm_quantile(np.diag([1.0, 1.0, 0.0])) == pytest.approx(math.sqrt(stats.chi2.ppf(0.95, 2)))
    assert tre.norm_quantile(np.diag([0.0, 9.0, 0.0])) == pytest.approx(3.0 * stats.norm.ppf(0.975), rel=1e-9)
    assert tre.norm_quantile(np.eye(2), 0.9) == pytest.approx(math.sqrt(-2.0 * math.log(0.1)), rel=1e-10)
    assert tre.norm_quantile(np.zeros((3, 3))) == 0.0


def test_quantiles_are_batched_and_cover_sampled_norms():
    """Over 200,000 samples the share within the 95 % bound is 0.95 +- 0.002 (4.1 standard errors:
    failure rate below 1e-4, and the sample is seeded)."""
    rng = np.random.default_rng(5)
    factors = rng.normal(size=(4, 3, 3))
    cov = factors @ np.swapaxes(factors, -1, -2)
    bounds = tre.norm_quantile(cov.reshape(2, 2, 3, 3)).reshape(4)
    samples = np.einsum("kij,nkj->nki", np.linalg.cholesky(cov), rng.normal(size=(50_000, 4, 3)))
    assert np.mean(np.linalg.norm(samples, axis=-1) <= bounds) == pytest.approx(0.95, abs=0.002)


@pytest.mark.parametrize("covariance, confidence, message", [
    (np.eye(3), 1.0, r"confidence must be in \(0, 1\), got 1.0"),
    (np.eye(4), 0.95, r"covariance: expected shape \(..., k, k\) with k = 2 or 3, got \(4, 4\)"),
    (np.full((2, 2), np.nan), 0.95, "covariance: NaN or infinite entries"),
    (-np.eye(2), 0.95, "covariance: not positive semi-definite"),
])
def test_bad_quantile_arguments_are_refused(covariance, confidence, message):
    with pytest.raises(RegistrationError, match=message):
        tre.norm_quantile(covariance, confidence)


# ------------------------------------------------------------------------------ across a guide axis

def test_the_lateral_covariance_drops_the_axis_component():
    fiducials, point = _fiducials(6), np.array([0.0, 10.0, -20.0])
    axis = np.array([0.2, -0.3, 1.0])
    basis = tre.lateral_basis(axis)
    assert np.allclose(basis @ basis.T, np.eye(2)) and np.allclose(basis @ axis, 0.0)
    full = tre.tre_covariance_mm2(fiducials, 0.3, point)
    lateral = tre.lateral_tre_covariance_mm2(fiducials, 0.3, point, axis)
    unit = axis / np.linalg.norm(axis)
    assert np.trace(lateral) == pytest.approx(np.trace(full) - unit @ full @ unit)
    assert tre.lateral_tre_bound_mm(fiducials, 0.3, point, axis) < tre.tre_bound_mm(fiducials, 0.3, point)


def test_the_total_bound_adds_the_targeting_error_in_the_plane():
    fiducials, target, axis = _fiducials(7), np.array([0.0, 0.0, -30.0]), np.array([0.0, 0.3, 1.0])
    lateral = tre.lateral_tre_bound_mm(fiducials, 0.3, target, axis)
    assert tre.total_target_error_bound_mm(fiducials, 0.3, target, axis, 0.0) == pytest.approx(lateral, rel=1e-9)
    total = tre.total_target_error_bound_mm(fiducials, 0.3, target, axis, 0.4)
    assert max(lateral, 0.4) < total < lateral + 0.4
    # a small registration error leaves the targeting bound; the same bound at another confidence is rescaled
    assert tre.total_target_error_bound_mm(fiducials, 1e-6, target, axis, 0.4) == pytest.approx(0.4, rel=1e-6)
    sigma = tre.targeting_sigma_mm(0.4, 0.95)
    assert tre.total_target_error_bound_mm(fiducials, 1e-6, target, axis, 0.4, 0.99, 0.95) == pytest.approx(
        sigma * math.sqrt(-2.0 * math.log(0.01)), rel=1e-6)


def test_the_total_bound_covers_the_sum_of_the_two_errors():
    """Monte Carlo of the combination rule alone: 200,000 lateral TREs drawn from their covariance
    plus isotropic targeting errors of the stated bound; coverage 0.95 +- 0.002 (4 standard errors)."""
    rng = np.random.default_rng(8)
    fiducials, target, axis = _fiducials(8, 6), np.array([40.0, -20.0, -60.0]), np.array([1.0, 0.5, 0.2])
    cov = tre.lateral_tre_covariance_mm2(fiducials, 0.5, target, axis)
    for targeting_bound in (0.1, 0.5, 1.5):
        bound = tre.total_target_error_bound_mm(fiducials, 0.5, target, axis, targeting_bound)
        errors = (rng.normal(size=(200_000, 2)) @ np.linalg.cholesky(cov).T
                  + rng.normal(size=(200_000, 2)) * tre.targeting_sigma_mm(targeting_bound, 0.95))
        assert np.mean(np.linalg.norm(errors, axis=1) <= bound) == pytest.approx(0.95, abs=0.002)


@pytest.mark.parametrize("call, message", [
    (lambda f: tre.predicted_tre_mm(f, -0.1, np.zeros(3)), "fle_mm must be finite and >= 0, got -0.1"),
    (lambda f: tre.predicted_tre_mm(f, 0.3, np.zeros((4, 2))), r"points_mm: expected shape \(..., 3\)"),
    (lambda f: tre.predicted_tre_mm(f, 0.3, [np.nan, 0, 0]), "points_mm: NaN or infinite coordinates"),
    (lambda f: tre.predicted_tre_mm(f[:2], 0.3, np.zeros(3)), "image_fiducials_mm: need 3 to 1000 points, got 2"),
    (lambda f: tre.lateral_tre_bound_mm(f, 0.3, np.zeros(3), [0, 0, 0]), "axis: expected finite non-zero"),
    (lambda f: tre.tre_jacobian(f, np.zeros((2, 3))), r"point_mm: expected one point \(3,\), got shape \(2, 3\)"),
    (lambda f: tre.total_target_error_bound_mm(f, 0.3, np.zeros(3), [0, 0, 1], -1.0),
     "targeting bound must be finite and >= 0 mm, got -1.0"),
    (lambda f: tre.total_target_error_bound_mm(f, 0.3, np.zeros((2, 3)), [0, 0, 1], 0.2),
     r"target_mm: expected one point \(3,\)"),
    (lambda f: tre.tre_bound_mm(f, 0.3, np.zeros(3), confidence=0.0), r"confidence must be in \(0, 1\), got 0.0"),
])
def test_bad_tre_arguments_are_refused(call, message):
    with pytest.raises(RegistrationError, match=message):
        call(_fiducials(9))
