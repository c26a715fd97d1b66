"""The issue's Monte Carlo acceptance (ground truth judges every figure), seeded and sized so that
a failure of correct code is negligible; the studies are registration.synthetic's (about 5 s of
CPU together). ``scripts/ros python -m registration.synthetic`` prints the same figures."""

from __future__ import annotations

import numpy as np
import pytest

from registration import synthetic


@pytest.fixture(scope="module")
def tre_study():
    return synthetic.tre_study()


def test_the_study_spans_the_head_deep_targets_included(tre_study):
    depth = synthetic.HEAD_RADIUS_MM - np.linalg.norm(synthetic.head_targets_mm(), axis=1)
    assert depth.max() == 90.0 and np.sum(depth >= 50.0) == 7 and np.sum(depth <= 10.0) == 8
    assert tre_study.registrations >= 1000 and tre_study.ratio.shape == (200, 15)


def test_predicted_rms_tre_matches_the_true_rms_tre_within_15_percent(tre_study):
    """Every one of 200 fiducial sets x 15 points: the true RMS TRE over 500 registrations within
    15 % of the prediction. TRE² is a weighted χ²_3 (weights λ_j, the covariance's eigenvalues), so
    the RMS of 500 draws has the relative standard error sqrt(Σλ²/(Σλ)² / 1000), at most 2.7 % in
    these sets (Σλ²/(Σλ)² <= 0.7: the translation part keeps every weight up): 15 % is over 5.5
    standard errors for each of the 3000 checks, a failure rate below 1e-4 over all of them."""
    assert np.max(np.abs(tre_study.ratio - 1.0)) <= 0.15
    assert abs(np.median(tre_study.ratio) - 1.0) < 0.01       # and no bias overall


def test_the_95_percent_bounds_cover_the_true_errors(tre_study):
    """1.5 million TREs (100,000 registrations at 15 points), the 3-D bound, the bound across a
    random guide axis, and the total target error bound with a targeting error of a random bound
    (100,000 cases): each covers 95 % ± 1 % (the standard errors are below 0.1 %)."""
    assert tre_study.coverage >= 0.93
    for coverage in (tre_study.coverage, tre_study.lateral_coverage, tre_study.total_coverage):
        assert 0.94 <= coverage <= 0.96


def test_pivot_calibration_recovers_the_tip_within_0_3_mm():
    """200 calibrations, each of 200 poses over a 25° cone with the tracker's default marker
    noise (0.1 mm lateral, 0.15 mm along the view: 0.11 mm / 0.18° per pose). The tip error's RMS is
    0.11 mm, so one calibration beyond 0.3 mm has a probability of about 1e-4; three of 200 (the
    test's margin) about 1e-6. The fit's covariance is conservative (mean Mahalanobis² 2.2 of 3: the
    orientation noise at the tip's lever arm is partly common to the tip and the divot)."""
    study = synthetic.pivot_study()
    assert np.mean(study.tip_error_mm <= 0.3) >= 0.99
    assert np.sqrt(np.mean(study.tip_error_mm ** 2)) <= 0.15
    assert 1.5 <= np.mean(study.tip_mahalanobis2) <= 4.0
    assert study.position_noise_mm == pytest.approx(0.11, abs=0.02)


def test_a_mistouched_fiducial_is_named_and_a_good_set_is_clean():
    """1000 sets each way (6-10 fiducials, FLE 0.2-0.5 mm). A 3 mm mis-touch is named in ~100 % of
    sets and a good set is failed at the 1 % false-alarm rate: clean 99 % ± 0.3 %, so 95 % is 13
    standard errors away."""
    study = synthetic.outlier_study()
    assert study.named >= 0.95 and study.wrong <= 0.02
    assert study.clean >= 0.95
