"""Pivot calibration: exact recovery, the refusals of motions that cannot determine the tip, and
bad poses."""

from __future__ import annotations

import numpy as np
import pytest

from registration import solvers, synthetic
from registration.solvers import RegistrationError
from targeting_core import se3


def test_exact_poses_give_the_tip_and_the_divot():
    poses = synthetic.pivot_motion(np.random.default_rng(0), 50)
    tip, pivot, rms = solvers.pivot_calibration(poses)
    assert np.allclose(tip, synthetic.POINTER_TIP_MM, atol=1e-9)
    assert np.allclose(pivot, synthetic.DIVOT_LOC_MM, atol=1e-9)
    assert rms < 1e-9


def test_the_fit_reports_its_motion_and_uncertainty():
    rng = np.random.default_rng(1)
    poses = synthetic.measured_poses(rng, synthetic.pivot_motion(rng, 200))
    fit = solvers.pivot_fit(poses)
    assert fit.poses == 200 and 20.0 < fit.rotation_deg <= 35.0           # a 25 deg cone, 10 deg of roll
    assert fit.axis_rotation_deg > 8.0                      # a cone tilts about two axes
    assert np.all(np.linalg.eigvalsh(fit.tip_covariance_mm2) > 0.0)
    assert fit.tip_error_mm == pytest.approx(np.sqrt(np.trace(fit.tip_covariance_mm2)))
    assert 0.02 < fit.tip_error_mm < 0.3
    residual = np.einsum("nij,j->ni", poses[:, :3, :3], fit.pointer_t_tip_mm) + poses[:, :3, 3] - fit.loc_t_pivot_mm
    assert fit.rms_mm == pytest.approx(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))), rel=1e-12)


def test_the_rotation_spread_is_the_largest_angle_from_the_mean():
    angles = np.radians([-12.0, -4.0, 4.0, 12.0])
    rot = se3.axis_angle_rotation(np.array([0.0, 1.0, 0.0]), angles)
    assert solvers.rotation_spread_deg(rot) == pytest.approx(12.0, abs=1e-6)


# ------------------------------------------------------------------------------ refusals

def test_too_few_poses_are_refused():
    poses = synthetic.pivot_motion(np.random.default_rng(2), solvers.MIN_PIVOT_POSES - 1)
    with pytest.raises(RegistrationError, match="needs at least 20 poses, got 19: the pointer was not seen long"):
        solvers.pivot_calibration(poses)


def test_too_little_rotation_is_refused():
    poses = synthetic.pivot_motion(np.random.default_rng(3), 200, cone_deg=4.0, spin_deg=2.0)
    with pytest.raises(RegistrationError, match=r"too little rotation .* spread [34]\.\d deg < 10 deg"):
        solvers.pivot_calibration(poses)


def test_rotation_about_one_axis_is_refused_naming_the_axis():
    rng = np.random.default_rng(4)
    poses = synthetic.measured_poses(rng, synthetic.pivot_motion(rng, 200, cone_deg=30.0, single_axis=True))
    with pytest.raises(RegistrationError, match=r"single axis only: the tip along pointer axis \(0.00, 1.00, 0.00\)"
                                                r" is unobservable \(0.\d deg RMS about the axes across it < 3 deg\)"):
        solvers.pivot_calibration(poses)


@pytest.mark.parametrize("change, message", [
    (lambda p: p[:, :3], r"expected an \(n, 4, 4\) array of poses, got shape \(40, 3, 4\)"),
    (lambda p: np.where(np.arange(40)[:, None, None] == 7, np.nan, p), r"contains NaN or infinite .* \[7\]"),
    (lambda p: p * np.where(np.arange(40)[:, None, None] == 3, 1.1, 1.0), r"not a rigid transform .* at indices \[3\]"),
])
def test_bad_poses_are_refused(change, message):
    poses = change(synthetic.pivot_motion(np.random.default_rng(5), 40))
    with pytest.raises(RegistrationError, match=message):
        solvers.pivot_calibration(poses)
