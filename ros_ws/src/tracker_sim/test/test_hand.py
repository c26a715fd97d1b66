"""The simulated hand (tracker_sim.hand) against the scene's ground truth: the tip on the point
or in the divot, the tremor's size and band, the mis-touch's offset, a pivot that pivot
calibration can solve, every fiducial touchable in full view, and bad settings refused."""

import numpy as np
import pytest

from targeting_core import se3
from targeting_core.contract import DrfVisibility
from tracker_sim.hand import (
    MAX_TOUCH_TILT_DEG,
    PIVOT_ROLL_DEG,
    PIVOT_WOBBLE_DEG,
    VIEW_MARGIN_DEG,
    Hand,
    HandError,
    HandSettings,
    Tremor,
    _pivot_rotations,
    touch_grip,
)
from tracker_sim.optotrak import Optotrak
from tracker_sim.scene import load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene()


def _tip_mm(scene, patient_T_pointer):
    """The true tip (3,) in patient_drf [mm] of a pointer pose (metres)."""
    return (patient_T_pointer[:3, :3] @ scene.pointer_t_tip_mm * 1e-3 + patient_T_pointer[:3, 3]) * 1e3


def _handle(scene, patient_T_pointer):
    """The handle's direction (tip towards the markers) in patient_drf."""
    return patient_T_pointer[:3, :3] @ (-scene.pointer_t_tip_mm / np.linalg.norm(scene.pointer_t_tip_mm))


def _outward(scene, point_mm):
    normal = point_mm - scene.phantom.center * 1e3
    return normal / np.linalg.norm(normal)


def test_touch_puts_the_tip_exactly_on_each_fiducial_without_tremor(scene):
    for name in scene.fiducials_image_mm:
        hand = Hand(scene, HandSettings("touch", name, tremor_mm=0.0))
        point = scene.true_fiducial_mm(name)
        for t in (0.0, 0.37, 12.5):
            pose = hand.patient_T_pointer(t)
            se3.validate_pose(pose, name=f"touch {name}")
            np.testing.assert_allclose(_tip_mm(scene, pose), point, atol=1e-9)
        # The shaft comes in along the inward normal, tilted no more than allowed, comfortably seen.
        tilt = np.degrees(np.arccos(_handle(scene, pose) @ _outward(scene, point)))
        assert tilt == pytest.approx(hand.grip.tilt_deg, abs=1e-6) and tilt <= MAX_TOUCH_TILT_DEG + 1e-9
        assert hand.grip.worst_view_deg <= scene.tracker.visibility_cone_deg - VIEW_MARGIN_DEG, name


def test_a_given_approach_is_kept_and_only_the_roll_chosen(scene):
    point = scene.true_fiducial_mm("F6")
    approach = -_outward(scene, point) + np.array([0.2, -0.1, 0.05])
    grip = touch_grip(scene, point, approach)
    np.testing.assert_allclose(grip.patient_R_pointer @ (-scene.pointer_t_tip_mm / np.linalg.norm(
        scene.pointer_t_tip_mm)), -approach / np.linalg.norm(approach), atol=1e-12)
    assert grip.tilt_deg == 0.0
    # The roll chosen is the best of all rolls about that shaft.
    rolls = [se3.axis_angle_rotation(-approach, np.radians(a)) @ grip.patient_R_pointer for a in range(0, 360, 10)]
    poses = np.array([se3.make_pose(r, (point - r @ scene.pointer_t_tip_mm) * 1e-3) for r in rolls])
    worst = scene.pointer.view_angles_deg(scene.loc_T_patient @ poses).max(axis=-1)
    assert grip.worst_view_deg <= worst.min() + 2.6  # the grid steps 5 deg of roll


def test_tremor_has_the_stated_rms_within_its_band():
    """The tremor is a deterministic sum of sinusoids: its RMS over 60 s is the stated one up to
    the cross terms (below 1 % here) for any seed, and its power lies in the band."""
    rate_hz, band = 200.0, (2.0, 6.0)
    t = np.arange(0.0, 60.0, 1.0 / rate_hz)
    for seed in range(5):
        offset = Tremor(0.3, band, seed).offset_mm(t)
        assert offset.shape == (len(t), 3)
        assert np.sqrt(np.mean(np.sum(offset ** 2, axis=1))) == pytest.approx(0.3, rel=0.02)
        spectrum = np.abs(np.fft.rfft(offset * np.hanning(len(t))[:, None], axis=0)) ** 2
        frequencies = np.fft.rfftfreq(len(t), 1.0 / rate_hz)
        inside = (frequencies >= band[0] - 0.2) & (frequencies <= band[1] + 0.2)
        assert spectrum[inside].sum() / spectrum.sum() > 0.99
    assert not np.any(Tremor(0.0, band).offset_mm(t))
    assert not np.allclose(Tremor(0.3, band, 1).offset_mm(t[:50]), Tremor(0.3, band, 2).offset_mm(t[:50]))


def test_touch_tremor_moves_the_tip_by_its_rms(scene):
    hand = Hand(scene, HandSettings("touch", "F3", tremor_mm=0.25), seed=4)
    point = scene.true_fiducial_mm("F3")
    tips = np.array([_tip_mm(scene, hand.patient_T_pointer(t)) for t in np.arange(0.0, 30.0, 0.01)])
    error = np.linalg.norm(tips - point, axis=1)
    assert np.sqrt(np.mean(error ** 2)) == pytest.approx(0.25, rel=0.03)
    np.testing.assert_allclose(tips.mean(axis=0), point, atol=0.01)  # centred on the point
    # The same seed and time give the same pose (a frame's truth follows from its stamp).
    again = Hand(scene, HandSettings("touch", "F3", tremor_mm=0.25), seed=4)
    np.testing.assert_array_equal(again.patient_T_pointer(7.25), hand.patient_T_pointer(7.25))


def test_mistouch_places_the_tip_off_the_point_tangent_to_the_head(scene):
    for distance_mm in (1.0, 3.0):
        settings = HandSettings("touch", "F3", 0.0, mistouch_fiducial="F3", mistouch_mm=distance_mm)
        hand = Hand(scene, settings, seed=1)
        point = scene.true_fiducial_mm("F3")
        offset = _tip_mm(scene, hand.patient_T_pointer(3.0)) - point
        assert np.linalg.norm(offset) == pytest.approx(distance_mm, abs=1e-9)
        assert abs(offset @ _outward(scene, point)) < 1e-9
        assert "MIS-TOUCH" in hand.describe()
    # Only the mis-touched fiducial is off.
    other = Hand(scene, HandSettings("touch", "F2", 0.0, mistouch_fiducial="F3", mistouch_mm=3.0))
    np.testing.assert_allclose(_tip_mm(scene, other.patient_T_pointer(1.0)), scene.true_fiducial_mm("F2"), atol=1e-9)


def test_pivot_keeps_the_tip_in_the_divot_and_turns_about_more_than_one_axis(scene):
    setup = scene.pointer_setup
    hand = Hand(scene, HandSettings("pivot"))
    times = np.arange(0.0, 20.0, 0.02)
    poses = np.array([hand.patient_T_pointer(t) for t in times])
    for pose in poses[::50]:
        se3.validate_pose(pose, name="pivot")
    # One frame's fast path is the batched motion the grip was chosen on.
    np.testing.assert_allclose(poses[::97, :3, :3], _pivot_rotations(
        hand.grip.patient_R_pointer, times[::97], setup.pivot_cone_deg, setup.pivot_period_s,
        scene.pointer_t_tip_mm), atol=1e-12)
    tips = poses[:, :3, :3] @ scene.pointer_t_tip_mm * 1e-3 + poses[:, :3, 3]
    np.testing.assert_allclose(tips * 1e3, np.broadcast_to(scene.patient_t_divot_mm, tips.shape), atol=1e-9)
    # The handle sweeps the cone (half-angle +- the wobble) about the central grip's axis.
    central = hand.grip.patient_R_pointer @ (-scene.pointer_t_tip_mm / np.linalg.norm(scene.pointer_t_tip_mm))
    handles = poses[:, :3, :3] @ (-scene.pointer_t_tip_mm / np.linalg.norm(scene.pointer_t_tip_mm))
    cone = np.degrees(np.arccos(np.clip(handles @ central, -1.0, 1.0)))
    assert cone.min() >= setup.pivot_cone_deg - PIVOT_WOBBLE_DEG - 1e-6
    assert cone.max() <= setup.pivot_cone_deg + PIVOT_WOBBLE_DEG + 1e-6
    assert cone.mean() == pytest.approx(setup.pivot_cone_deg, abs=0.5)
    # The rotation spread: at least the cone, about three independent axes (cone plane and roll).
    rotvec_deg = np.degrees(se3.so3_log(hand.grip.patient_R_pointer.T @ poses[:, :3, :3]))
    assert np.linalg.norm(rotvec_deg, axis=1).max() >= setup.pivot_cone_deg
    spread_deg = np.sqrt(np.linalg.eigvalsh(np.cov(rotvec_deg.T)))
    assert spread_deg[0] > 0.4 * PIVOT_ROLL_DEG and spread_deg[1] > 0.5 * setup.pivot_cone_deg
    # So the pivot equations R_i tip + t_i = divot have one well-conditioned solution.
    system = np.concatenate([poses[:, :3, :3], -np.broadcast_to(np.eye(3), (len(poses), 3, 3))], axis=2)
    solution, *_ = np.linalg.lstsq(system.reshape(-1, 6), -poses[:, :3, 3].reshape(-1) * 1e3, rcond=None)
    np.testing.assert_allclose(solution[:3], scene.pointer_t_tip_mm, atol=1e-6)
    np.testing.assert_allclose(solution[3:], scene.patient_t_divot_mm, atol=1e-6)
    assert np.linalg.cond(system.reshape(-1, 6)) < 100.0


def test_every_fiducial_is_touched_and_the_pivot_swept_in_full_view(scene):
    """Through the tracker model: every frame of 2 s of each touch (default tremor) and of 12 s
    of pivoting (three turns) sees all four pointer markers."""
    tracker = Optotrak(scene.tracked_bodies, scene.tracker, seed=3)
    ready = scene.ready_base_T_tcp
    cases = [(HandSettings("touch", name, scene.pointer_setup.tremor_mm), np.arange(0.0, 2.0, 0.02))
             for name in scene.fiducials_image_mm] + [(HandSettings("pivot"), np.arange(0.0, 12.0, 0.02))]
    for settings, times in cases:
        hand = Hand(scene, settings, seed=5)
        for t in times:
            pointer = tracker.measure(scene.true_tracked_poses(ready, hand.patient_T_pointer(t)), t)[3]
            assert pointer.status == DrfVisibility.OK and pointer.markers_seen == 4, (settings, t, pointer.message)
            assert pointer.name == "pointer"


def test_away_and_touch_without_a_fiducial_show_no_pointer(scene):
    away = Hand(scene, HandSettings())
    assert away.patient_T_pointer(1.0) is None and "hand_mode away" in away.away_reason
    assert "away" in away.describe()
    unset = Hand(scene, HandSettings("touch", ""))
    assert unset.patient_T_pointer(1.0) is None and "without hand_fiducial" in unset.away_reason


@pytest.mark.parametrize("settings, words", [
    (HandSettings("hover"), "hand_mode 'hover' is not one of away, pivot, touch"),
    (HandSettings("touch", "F9"), "hand_fiducial 'F9' is not a fiducial of the scene"),
    (HandSettings("touch", "F1", mistouch_fiducial="f1"), "hand_mistouch_fiducial 'f1'"),
    (HandSettings("touch", "F1", tremor_mm=-0.1), "hand_tremor_mm must be in"),
    (HandSettings("touch", "F1", tremor_mm=float("nan")), "hand_tremor_mm must be in"),
    (HandSettings("touch", "F1", mistouch_fiducial="F1", mistouch_mm=80.0), "hand_mistouch_mm must be in"),
])
def test_bad_settings_are_refused_naming_the_parameter(scene, settings, words):
    with pytest.raises(HandError, match=words):
        Hand(scene, settings)
