"""Paired-point registration, the FLE from the FRE and the outlier test, against known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from registration import solvers, synthetic
from registration.solvers import RegistrationError
from targeting_core import se3

NAMES = [f"F{i + 1}" for i in range(8)]


def _case(seed=0, count=8):
    rng = np.random.default_rng(seed)
    image = synthetic.head_fiducials(rng, count)
    patient_T_image = synthetic.random_pose(rng)
    return rng, image, patient_T_image, se3.transform_points(patient_T_image, image)


@pytest.mark.parametrize("seed", range(5))
def test_exact_points_give_the_true_pose_and_zero_fre(seed):
    _, image, patient_T_image, patient = _case(seed)
    estimate, fre = solvers.register_paired_points(image, patient)
    assert np.allclose(estimate, patient_T_image, atol=1e-9)
    assert fre < 1e-9


def test_half_turns_and_planar_sets_need_the_reflection_fix():
    image = np.array([[0.0, 0.0, 0.0], [80.0, 0.0, 0.0], [0.0, 60.0, 0.0], [50.0, 40.0, 0.0]])  # planar
    for axis in np.eye(3):
        patient_T_image = se3.make_pose(se3.axis_angle_rotation(axis, math.pi), [10.0, -20.0, 30.0])
        estimate, fre = solvers.register_paired_points(image, se3.transform_points(patient_T_image, image))
        assert np.linalg.det(estimate[:3, :3]) == pytest.approx(1.0)
        assert np.allclose(estimate, patient_T_image, atol=1e-9) and fre < 1e-9


def test_fre_is_the_rms_residual_of_the_least_squares_fit():
    rng, image, patient_T_image, patient = _case(3)
    touched = patient + rng.normal(size=patient.shape) * 0.4
    estimate, fre = solvers.register_paired_points(image, touched)
    residuals = solvers.fiducial_residuals_mm(estimate, image, touched)
    assert fre == pytest.approx(math.sqrt(np.mean(residuals ** 2)), rel=1e-12)
    for delta in (np.array([0.01, 0, 0, 0, 0, 0]), np.array([0, 0, 0, 0, 1e-4, 0])):  # any move increases it
        moved = estimate @ se3.se3_exp(delta)
        assert np.mean(solvers.fiducial_residuals_mm(moved, image, touched) ** 2) > fre ** 2


def test_fle_from_fre():
    assert solvers.fle_from_fre_mm(0.3, 6) == pytest.approx(0.3 * math.sqrt(1.5))
    assert solvers.fle_from_fre_mm(0.0, 3) == 0.0
    with pytest.raises(RegistrationError, match="at least 3 fiducials"):
        solvers.fle_from_fre_mm(0.3, 2)
    with pytest.raises(RegistrationError, match="fre_mm must be finite"):
        solvers.fle_from_fre_mm(float("nan"), 6)


def test_the_fle_from_the_fre_is_unbiased_in_the_square():
    """E[FRE²] = (1 - 2/N) FLE²: over 4000 sets the mean of fle_from_fre² is FLE² within 3 % (its
    standard error here is 0.6 %: failure rate below 1e-6)."""
    rng, image, patient_T_image, patient = _case(4, 6)
    fle = 0.4
    touched = synthetic.localised(rng, patient, fle, (4000,))
    estimate = solvers.fit_rigid(np.broadcast_to(image, touched.shape), touched)
    fre2 = np.mean(np.sum((se3.transform_points(estimate, image) - touched) ** 2, axis=-1), axis=-1)
    assert np.mean(fre2) * 6 / 4 == pytest.approx(fle ** 2, rel=0.03)


# ------------------------------------------------------------------------------ bad input

@pytest.mark.parametrize("image, patient, message", [
    (np.zeros((2, 3)), np.zeros((2, 3)), "image_mm: need 3 to 1000 points, got 2"),
    (np.eye(3), np.eye(4)[:, :3], r"patient_mm: expected the shape of image_mm \(3, 3\), got \(4, 3\)"),
    (np.ones((4, 2)), np.ones((4, 2)), r"image_mm: expected an \(n, 3\) array of points, got shape \(4, 2\)"),
    ([[0, 0, 0], [50, 0, 0], [0, np.nan, 50]], np.eye(3), r"image_mm: NaN or infinite coordinates at point\(s\) \[2\]"),
    (100 * np.eye(3), [[0, 0, 0], [np.inf, 0, 0], [0, 1, 0]], r"patient_mm: NaN or infinite .* \[1\]"),
    ([[0, 0, 0], [50, 0, 0], [100, 0.1, 0], [150, 0, 0.1]], 100 * np.eye(4)[:, :3],
     "image_mm: points are collinear"),
    (100 * np.eye(4)[:, :3], [[0, 0, 0], [50, 0, 0], [0, 50, 0], [0, 50, 0.2]],
     "patient_mm: points 2 and 3 coincide .0.200 mm apart"),
])
def test_bad_points_are_refused_with_what_was_wrong(image, patient, message):
    with pytest.raises(RegistrationError, match=message):
        solvers.register_paired_points(image, patient)


# ------------------------------------------------------------------------------ outlier test

def test_a_clean_set_passes_and_says_why():
    rng, image, _, patient = _case(5)
    test = solvers.outlier_test(NAMES, image, synthetic.localised(rng, patient, 0.3), 0.3)
    assert test.outlier is None and test.fre_without_mm is None and test.p_value >= 0.01
    assert test.dof == 18 and test.message.startswith("clean: FRE")


def test_a_mistouched_fiducial_is_named_with_the_fre_without_it():
    rng, image, _, patient = _case(6)
    touched = synthetic.localised(rng, patient, 0.3)
    touched[4] += [0.0, 3.0, 0.0]
    test = solvers.outlier_test(NAMES, image, touched, 0.3)
    assert test.outlier == "F5" and test.p_value < 1e-6
    assert test.fre_without_mm < 0.5 * test.fre_mm
    assert test.message.startswith("F5 is an outlier: FRE") and "without F5 the FRE is" in test.message
    assert test.statistic == pytest.approx(8 * test.fre_mm ** 2 / (0.3 ** 2 / 3))


def test_three_fiducials_cannot_name_an_outlier():
    _, image, _, patient = _case(7, 3)
    touched = patient.copy()
    touched[0] += [5.0, 0.0, 0.0]
    test = solvers.outlier_test(NAMES[:3], image, touched, 0.1)
    assert test.outlier is None and test.p_value < 0.01 and "3 fiducials cannot name an outlier" in test.message


@pytest.mark.parametrize("names, fle, false_alarm, message", [
    (NAMES[:7], 0.3, 0.01, "names: expected 8 names, one per fiducial, got 7"),
    (NAMES, 0.0, 0.01, "fle_mm must be > 0 for the outlier test"),
    (NAMES, -1.0, 0.01, "fle_mm must be finite and >= 0, got -1.0"),
    (NAMES, 0.3, 0.7, r"false_alarm must be in \(0, 0.5\), got 0.7"),
])
def test_bad_outlier_test_arguments_are_refused(names, fle, false_alarm, message):
    _, image, _, patient = _case(8)
    with pytest.raises(RegistrationError, match=message):
        solvers.outlier_test(names, image, patient, fle, false_alarm)
