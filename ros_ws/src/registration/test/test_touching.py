"""registration.touching: pairing, the tip in patient_drf, a touch's mean and its error, the
session's registration (no ROS). Random tests are seeded; statistical tolerances are several
standard errors wide (failure rate far below 1e-6)."""

import array
import math
import re

import numpy as np
import pytest

from registration import touching
from registration.solvers import RegistrationError
from targeting_core import se3

RNG_SEED = 25


def random_pose_mm(rng, scale_mm=200.0):
    axis = rng.normal(size=3)
    return se3.make_pose(se3.axis_angle_rotation(axis / np.linalg.norm(axis), rng.uniform(0.2, 2.5)),
                         rng.normal(scale=scale_mm, size=3))


def test_to_mm_scales_translations_only():
    pose = se3.make_pose(se3.axis_angle_rotation(np.array([0.0, 0.0, 1.0]), 0.3), [0.1, -0.2, 1.5])
    scaled = touching.to_mm(np.stack([pose, pose]))
    assert np.allclose(scaled[:, :3, 3], [100.0, -200.0, 1500.0])
    assert np.allclose(scaled[:, :3, :3], pose[:3, :3])
    assert np.allclose(pose[:3, 3], [0.1, -0.2, 1.5])  # the input is not changed


def test_pair_by_stamp_keeps_frames_of_both_bodies_only():
    a = [(1.00, np.eye(4) * 1), (1.01, np.eye(4) * 2), (1.02, np.eye(4) * 3)]
    b = [(1.01, np.eye(4) * 20), (1.02, np.eye(4) * 30), (1.03, np.eye(4) * 40)]
    stamps, first, second = touching.pair_by_stamp(a, b)
    assert np.allclose(stamps, [1.01, 1.02])
    assert np.allclose(first[:, 0, 0], [2, 3]) and np.allclose(second[:, 0, 0], [20, 30])
    stamps, first, second = touching.pair_by_stamp(a, [])
    assert stamps.shape == (0,) and first.shape == (0, 4, 4) and second.shape == (0, 4, 4)


def test_tip_positions_are_the_tip_in_patient_drf():
    rng = np.random.default_rng(RNG_SEED)
    loc_T_patient = random_pose_mm(rng, 1500.0)
    patient_T_pointer = np.stack([random_pose_mm(rng) for _ in range(5)])
    tip = np.array([3.0, -2.0, 160.0])
    tips = touching.tip_positions_mm(np.broadcast_to(loc_T_patient, (5, 4, 4)), loc_T_patient @ patient_T_pointer, tip)
    expected = np.einsum("nij,j->ni", patient_T_pointer[:, :3, :3], tip) + patient_T_pointer[:, :3, 3]
    assert np.allclose(tips, expected, atol=1e-9)


def test_tip_frame_variance_matches_monte_carlo():
    """Perturb both DRF poses by twists drawn from their covariances (body frame, m and rad) and
    compare E|δtip|² with the first-order prediction: 40000 draws give a relative standard error
    of about 0.7 %; the tolerance is 5 %."""
    rng = np.random.default_rng(RNG_SEED)
    a, scale = rng.normal(size=(6, 6)), np.diag([1e-4] * 3 + [5e-4] * 3)   # m, rad
    pointer_cov = scale @ a @ a.T @ scale
    patient_cov = np.diag([2e-8, 1e-8, 3e-8, 2e-7, 1e-7, 3e-7])
    loc_T_patient = random_pose_mm(rng, 1500.0)
    loc_T_pointer = loc_T_patient @ random_pose_mm(rng, 150.0)
    tip = np.array([2.0, 1.0, 170.0])
    true_tip = touching.tip_positions_mm(loc_T_patient[None], loc_T_pointer[None], tip)[0]
    n = 40000
    xi_pointer = rng.multivariate_normal(np.zeros(6), pointer_cov, size=n)
    xi_patient = rng.multivariate_normal(np.zeros(6), patient_cov, size=n)
    to_mm = np.array([1e3] * 3 + [1.0] * 3)
    measured_pointer = loc_T_pointer @ se3.se3_exp(xi_pointer * to_mm)
    measured_patient = loc_T_patient @ se3.se3_exp(xi_patient * to_mm)
    tips = touching.tip_positions_mm(measured_patient, measured_pointer, tip)
    empirical = float(np.mean(np.sum((tips - true_tip) ** 2, axis=1)))
    predicted = touching.tip_frame_variance_mm2(pointer_cov, patient_cov, tip, true_tip)
    assert predicted == pytest.approx(empirical, rel=0.05)


def test_a_still_touch_is_averaged_and_its_error_estimated():
    """White tip noise of 0.3 mm per axis over 100 frames: the mean's squared error is 3 σ² / n;
    the estimate from the scatter agrees with the truth over 2000 touches within 10 % (standard
    error about 2 %)."""
    rng = np.random.default_rng(RNG_SEED)
    true = np.array([10.0, -20.0, 30.0])
    errors, estimates = [], []
    for _ in range(2000):
        tips = true + rng.normal(scale=0.3, size=(100, 3))
        touch = touching.average_touch("F1", tips, still_spread_mm=1.0, min_frames=20)
        errors.append(np.sum((touch.patient_mm - true) ** 2))
        estimates.append(touch.variance_mm2)
    assert touch.name == "F1" and touch.frames == 100
    assert touch.spread_mm == pytest.approx(0.3 * math.sqrt(3), rel=0.15)
    assert np.mean(estimates) == pytest.approx(np.mean(errors), rel=0.10)
    assert np.mean(errors) == pytest.approx(3 * 0.09 / 100, rel=0.10)


def test_correlated_noise_is_counted():
    """AR(1) tip noise with lag-1 correlation 0.5 over 100 frames: the mean errs three times more
    (in variance) than white frames would say; the batch-means estimate agrees with the truth
    within 15 % over 2000 touches (measured -5 %; standard error about 2 %)."""
    rng = np.random.default_rng(RNG_SEED)
    rho, sigma = 0.5, 0.2
    noise = np.empty((2000, 100, 3))
    noise[:, 0] = rng.normal(scale=sigma, size=(2000, 3))
    for k in range(1, 100):
        noise[:, k] = rho * noise[:, k - 1] + rng.normal(scale=sigma * math.sqrt(1 - rho ** 2), size=(2000, 3))
    touches = [touching.average_touch("F2", tips, still_spread_mm=2.0, min_frames=20) for tips in noise]
    errors = [np.sum(t.patient_mm ** 2) for t in touches]
    assert np.mean([t.variance_mm2 for t in touches]) == pytest.approx(np.mean(errors), rel=0.15)
    assert np.mean(errors) > 2.5 * 3 * sigma ** 2 / 100


def test_a_tremor_of_a_few_hertz_averages_out():
    """The simulated hand's tremor: 0.2 mm RMS in 2-6 Hz (sinusoids of random frequency and phase),
    1 s at 100 Hz. Its mean over the window errs little (measured 0.013 mm RMS); the estimate
    stays above that (measured 0.031 mm) and below 0.05 mm (where an AR(1) model said 0.2 mm)."""
    rng = np.random.default_rng(RNG_SEED)
    t = np.arange(100) / 100.0
    frequencies = rng.uniform(2.0, 6.0, size=(2000, 3, 8))
    phases = rng.uniform(0.0, 2 * np.pi, size=(2000, 3, 8))
    tremor = np.sin(2 * np.pi * frequencies[..., None] * t + phases[..., None]).sum(axis=2).transpose(0, 2, 1)
    tremor *= 0.2 / np.sqrt(np.mean(np.sum(tremor ** 2, axis=2)))
    touches = [touching.average_touch("F6", tips, still_spread_mm=1.0, min_frames=20) for tips in tremor]
    true_mm2 = np.mean([np.sum(t.patient_mm ** 2) for t in touches])
    estimate_mm2 = np.mean([t.variance_mm2 for t in touches])
    assert true_mm2 < estimate_mm2 < 0.05 ** 2, (true_mm2, estimate_mm2)


def test_the_tracker_figure_floors_the_estimate():
    tips = np.zeros((50, 3)) + np.array([1.0, 2.0, 3.0])
    touch = touching.average_touch("F3", tips, 1.0, 20, touching.TrackerNoise(0.2, 0.02))
    assert touch.variance_mm2 == pytest.approx(0.004) and touch.spread_mm == 0.0
    assert np.allclose(touch.patient_mm, [1.0, 2.0, 3.0])


def test_a_moving_pointer_is_refused_and_the_trackers_noise_is_not_motion():
    """A 4 mm slide over the window (1.17 mm RMS) is refused; tracker noise of 0.8 mm RMS per frame
    with a tremor of 0.2 mm is still (0.2 mm beyond the noise), though its spread is 0.82 mm."""
    rng = np.random.default_rng(RNG_SEED)
    slide = np.linspace(0.0, 4.0, 100)[:, None] * np.array([1.0, 0.0, 0.0])
    noise = touching.TrackerNoise(0.64, 0.01)
    with pytest.raises(RegistrationError, match=r"touch F4: the pointer is not still \(tip spread 1\.1\d\d mm RMS over "
                                                r"100 frames, 0\.8\d\d mm beyond the tracker's noise of 0\.800 mm: "
                                                r"more than still_spread_mm 0\.5\)"):
        touching.average_touch("F4", slide, 0.5, 20, noise)
    still = rng.normal(scale=0.8 / math.sqrt(3), size=(100, 3)) + rng.normal(scale=0.2 / math.sqrt(3), size=(100, 3))
    touch = touching.average_touch("F4", still, 0.5, 20, noise)
    assert touch.spread_mm > 0.7


def test_too_few_frames_are_refused():
    with pytest.raises(RegistrationError, match="touch F5: only 5 tracker frames saw both the pointer and the "
                                                "patient DRF, 20 needed"):
        touching.average_touch("F5", np.zeros((5, 3)), 1.0, 20)


def test_a_tip_parameter_is_three_finite_numbers_or_none():
    tip = touching.tip_from_parameter(array.array("q", [1, 2, 160]), 0.25)
    assert np.allclose(tip.pointer_t_tip_mm, [1.0, 2.0, 160.0]) and tip.variance_mm2 == pytest.approx(0.0625)
    assert touching.tip_from_parameter([], 0.25) is None
    for bad, shown in (([1.0, 2.0], "[1.0, 2.0]"), ([1.0, math.nan, 3.0], "[1.0, nan, 3.0]"),
                       ([True, 2.0, 3.0], "[True, 2.0, 3.0]"), ("1 2 3", "'1 2 3'"), (7.0, "7.0")):
        with pytest.raises(ValueError, match=re.escape(f"pointer_tip_mm must be [] or 3 finite numbers x y z [mm], "
                                                       f"got {shown}")):
            touching.tip_from_parameter(bad, 0.25)


def test_combined_fle_adds_the_independent_errors():
    tip = touching.PointerTip(np.array([0.0, 0.0, 150.0]), 0.04, "test")
    touches = [touching.Touch("A", np.zeros(3), 0.2, 100, 0.01), touching.Touch("B", np.zeros(3), 0.2, 100, 0.03)]
    assert touching.combined_fle_mm(0.3, tip, touches) == pytest.approx(math.sqrt(0.09 + 0.04 + 0.02))


# ------------------------------------------------------------------------------ the session

IMAGE_MM = np.array([[-6.24, -63.27, 68.65], [-71.08, -8.92, 82.01], [69.32, -23.73, 76.72], [-52.79, 54.03, 101.73],
                     [66.07, 41.48, 97.25], [-24.93, -22.79, 112.05], [26.02, -20.01, 114.27], [7.87, 51.17, 122.55]])
NAMES = tuple(f"F{i}" for i in range(1, 9))
TIP = touching.PointerTip(np.array([1.0, -2.0, 165.0]), 0.01, "test")


def touched_session(patient_T_image, noise_mm=0.0, offsets=None, seed=RNG_SEED):
    """A session whose touches are the image fiducials through ``patient_T_image``, with white
    noise of ``noise_mm`` per axis and per-name ``offsets`` [mm]."""
    rng = np.random.default_rng(seed)
    session = touching.Session(TIP)
    patient = se3.transform_points(patient_T_image, IMAGE_MM) + rng.normal(scale=noise_mm, size=IMAGE_MM.shape)
    for name, place in zip(NAMES, patient, strict=True):
        place = place + (offsets or {}).get(name, np.zeros(3))
        session.store(touching.Touch(name, place, 0.1, 100, 0.0025))
    return session


def test_the_session_registers_touches_to_their_image_places():
    rng = np.random.default_rng(RNG_SEED)
    patient_T_image = random_pose_mm(rng)
    result = touched_session(patient_T_image).register(NAMES, IMAGE_MM.ravel(), 0.3)
    assert np.allclose(result.patient_T_image, patient_T_image, atol=1e-9)
    assert result.fre_mm < 1e-9 and np.all(result.residuals_mm < 1e-9)
    assert result.names == NAMES and np.allclose(result.image_mm, IMAGE_MM)
    assert result.fle_mm == pytest.approx(math.sqrt(0.09 + 0.01 + 0.0025))
    assert result.outlier == "" and "clean" in result.message
    assert np.allclose(result.pointer_t_tip_mm, TIP.pointer_t_tip_mm)


def test_pairing_is_by_name_whatever_the_order():
    rng = np.random.default_rng(RNG_SEED)
    patient_T_image = random_pose_mm(rng)
    order = [3, 0, 7, 5, 1]
    result = touched_session(patient_T_image).register([NAMES[i] for i in order], IMAGE_MM[order].ravel(), 0.3)
    assert np.allclose(result.patient_T_image, patient_T_image, atol=1e-9)


def test_a_mistouched_fiducial_is_named():
    rng = np.random.default_rng(RNG_SEED)
    patient_T_image = random_pose_mm(rng)
    session = touched_session(patient_T_image, noise_mm=0.3 / math.sqrt(3), offsets={"F3": np.array([0.0, 3.0, 0.0])})
    result = session.register(NAMES, IMAGE_MM.ravel(), 0.3)
    assert result.outlier == "F3" and "F3 is an outlier" in result.message
    assert int(np.argmax(result.residuals_mm)) == 2


def test_retouching_replaces_and_a_new_tip_drops_the_touches():
    session = touched_session(np.eye(4))
    assert session.store(touching.Touch("F1", np.ones(3), 0.1, 50, 0.001)) is True
    assert np.allclose(session.touches["F1"].patient_mm, 1.0)
    assert session.store(touching.Touch("G9", np.ones(3), 0.1, 50, 0.001)) is False
    new_tip = touching.PointerTip(np.array([0.0, 0.0, 150.0]), 0.02, "pivot")
    assert session.set_tip(new_tip) == sorted([*NAMES, "G9"])
    assert session.touches == {} and session.tip is new_tip


@pytest.mark.parametrize(("names", "image", "fle", "message"), [
    (NAMES[:2], IMAGE_MM[:2].ravel(), 0.3, r"2 fiducial\(s\) given: a rigid registration needs at least 3"),
    (("F1", "F2", "F1"), IMAGE_MM[:3].ravel(), 0.3, r"fiducial name\(s\) given twice: F1"),
    (("F1", " ", "F3"), IMAGE_MM[:3].ravel(), 0.3, "a fiducial name is empty"),
    (NAMES[:4], IMAGE_MM[:4].ravel()[:-1], 0.3, "image_mm holds 11 values for 4 fiducials: 3 per fiducial"),
    (NAMES[:4], np.where(np.arange(12) == 4, np.nan, IMAGE_MM[:4].ravel()), 0.3,
     r"image place of F2 is not finite \(NaN or infinite\)"),
    (NAMES[:4], IMAGE_MM[:4].ravel(), -0.1, "image_fle_mm must be finite and >= 0, got -0.1"),
    (("F1", "F2", "X7"), IMAGE_MM[:3].ravel(), 0.3, r"not touched: X7 \(touched: F1, F2, F3"),
    (NAMES[:3], np.tile([1.0, 2.0, 3.0], 3), 0.3, "points 0 and 1 coincide"),
])
def test_bad_requests_are_refused_naming_what_is_wrong(names, image, fle, message):
    with pytest.raises(RegistrationError, match=message):
        touched_session(np.eye(4)).register(names, image, fle)


def test_nothing_registers_before_the_pointer_is_calibrated():
    with pytest.raises(RegistrationError, match="the pointer is not calibrated yet"):
        touching.Session().register(NAMES, IMAGE_MM.ravel(), 0.3)
