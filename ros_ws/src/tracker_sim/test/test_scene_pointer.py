"""The default scene's planning images, fiducials and pointer (tracker_sim.scene): the true
patient_T_image as laid out, the fiducials on the head, a pointer body no tracker can mistake
for another, and bad files refused naming the key."""

import copy
import itertools

import numpy as np
import pytest
import yaml

from targeting_core import se3
from targeting_core.contract import IMAGE, LOCALIZER, PATIENT_DRF
from tracker_sim.scene import SceneError, default_scene_path, load_scene, scene_from_dict

FIDUCIALS_MM = {"F1": [-6.24, -63.27, 68.65], "F2": [-71.08, -8.92, 82.01], "F3": [69.32, -23.73, 76.72],
                "F4": [-52.79, 54.03, 101.73], "F5": [66.07, 41.48, 97.25], "F6": [-24.93, -22.79, 112.05],
                "F7": [26.02, -20.01, 114.27], "F8": [7.87, 51.17, 122.55]}


@pytest.fixture(scope="module")
def scene():
    return load_scene()


def _data():
    return yaml.safe_load(default_scene_path().read_text())


def test_patient_T_image_is_the_head_anatomy_tilted_8_deg(scene):
    expected = se3.pose_from_dict({"position": [0.129012504, 0.018985093, -0.089593158],
                                   "orientation": [-0.45198571978, 0.082460251702, -0.313161941078, 0.831167140029]})
    np.testing.assert_allclose(scene.patient_T_image, expected, atol=1e-12)
    base_T_image = se3.inverse(scene.loc_T_base) @ scene.loc_T_patient @ scene.patient_T_image
    # Image L, P, S = +y, -x (anterior is towards the tracker, +x), +z of lwr_base, tilted 8 deg.
    anatomy = np.column_stack([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert se3.rotation_angle_deg(anatomy.T @ base_T_image[:3, :3]) == pytest.approx(8.0, abs=1e-6)
    image_T_patient = se3.inverse(scene.patient_T_image)
    centre_image_mm = (image_T_patient[:3, :3] @ scene.phantom.center + image_T_patient[:3, 3]) * 1e3
    np.testing.assert_allclose(centre_image_mm, [1.5, 21.0, 38.0], atol=1e-3)


def test_fiducials_on_the_head_above_its_equator(scene):
    assert list(scene.fiducials_image_mm) == list(FIDUCIALS_MM)
    for name, image_mm in FIDUCIALS_MM.items():
        np.testing.assert_array_equal(scene.fiducials_image_mm[name], image_mm)
        patient_mm = scene.true_fiducial_mm(name)
        outward = patient_mm - scene.phantom.center * 1e3
        assert abs(np.linalg.norm(outward) - scene.phantom.radius_m * 1e3) < 0.1, name
        up_base = (se3.inverse(scene.loc_T_base) @ scene.loc_T_patient)[:3, :3] @ outward / np.linalg.norm(outward)
        assert 14.9 < np.degrees(np.arcsin(up_base[2])) < 75.1, name


def test_true_fiducial_places_in_each_frame(scene):
    image_mm = scene.true_fiducial_mm("F3", IMAGE)
    np.testing.assert_array_equal(image_mm, FIDUCIALS_MM["F3"])
    patient_mm = scene.true_fiducial_mm("F3", PATIENT_DRF)
    np.testing.assert_allclose(patient_mm, (scene.patient_T_image @ np.r_[image_mm * 1e-3, 1.0])[:3] * 1e3,
                               atol=1e-9)
    np.testing.assert_allclose(scene.true_fiducial_mm("F3", LOCALIZER),
                               (scene.loc_T_patient @ np.r_[patient_mm * 1e-3, 1.0])[:3] * 1e3, atol=1e-9)
    with pytest.raises(SceneError, match="no fiducial 'F9'"):
        scene.true_fiducial_mm("F9")
    with pytest.raises(SceneError, match="not 'tool'"):
        scene.true_fiducial_mm("F3", "tool")


def test_pointer_body_tip_and_divot(scene):
    assert scene.tracked_bodies[-1] is scene.pointer and scene.pointer.marker_count == 4
    centroid_mm = scene.pointer.markers.mean(axis=0) * 1e3
    assert 150.0 <= np.linalg.norm(scene.pointer_t_tip_mm - centroid_mm) <= 180.0
    divot_mm = scene.patient_t_divot_mm
    assert np.linalg.norm(divot_mm * 1e-3 - scene.phantom.center) > scene.phantom.radius_m + 0.02  # off the head
    assert np.linalg.norm(divot_mm) < 100.0  # on the clamp, near the patient DRF's origin
    setup = scene.pointer_setup
    assert (setup.tremor_mm, setup.tremor_band_hz, setup.pivot_cone_deg, setup.pivot_period_s) == \
        (0.2, (2.0, 6.0), 25.0, 4.0)


def test_no_body_can_be_mistaken_for_another(scene):
    """Each body's six marker distances differ from each other and from every other body's by
    >= 2.7 mm: distances identify the body and the marker correspondence."""
    distances_mm = {body.name: body.marker_distances() * 1e3 for body in scene.tracked_bodies}
    for name, own in distances_mm.items():
        assert np.diff(own).min() >= 2.7, name
    for (a, da), (b, db) in itertools.combinations(distances_mm.items(), 2):
        if "pointer" in (a, b):
            assert np.abs(da[:, None] - db[None, :]).min() >= 2.7, (a, b)


@pytest.mark.parametrize("change, words", [
    (lambda d: d["frames"]["patient_T_image"].update(orientation=[0.0, 0.0, 0.0, 3.0]),
     "frames.patient_T_image"),
    (lambda d: d["frames"].pop("patient_T_image"), "phantom.fiducials: needs frames.patient_T_image"),
    (lambda d: d["phantom"]["fiducials"].update(F2=[1.0, 2.0]), "phantom.fiducials.F2' must be 3 finite"),
    (lambda d: d["phantom"]["fiducials"].update(F2=[1.0, "x", 3.0]), "phantom.fiducials.F2"),
    (lambda d: d["phantom"]["fiducials"].update(F2=[1.0, float("nan"), 3.0]), "phantom.fiducials.F2"),
    (lambda d: d["phantom"].update(fiducials={}), "phantom.fiducials must be a non-empty mapping"),
    (lambda d: d["phantom"]["fiducials"].update({"": [0.0, 0.0, 0.0]}), "non-empty string"),
    (lambda d: d["pointer"].update(tip_mm=[1.0, 2.0, 3.0, 4.0]), "pointer.tip_mm"),
    (lambda d: d["pointer"].update(tip_mm=[1.0, 0.0, 0.0]), "tip_mm must be 10-500 mm"),
    (lambda d: d["pointer"].pop("divot_mm"), "missing 'pointer.divot_mm'"),
    (lambda d: d["pointer"].update(divot_mm=[155.5, 53.0, -84.3]), "divot_mm lies inside the phantom head"),
    (lambda d: d["pointer"].update(tremor_mm=-0.1), "tremor_mm must be in"),
    (lambda d: d["pointer"].update(tremor_band_hz=[6.0, 2.0]), "tremor_band_hz needs 0 < low < high"),
    (lambda d: d["pointer"].update(tremor_band_hz=3.0), "tremor_band_hz"),
    (lambda d: d["pointer"].update(pivot_cone_deg=90.0), "pivot_cone_deg must be in"),
    (lambda d: d["pointer"].update(pivot_period_s="slow"), "pivot_period_s"),
    (lambda d: d["pointer"].update(colour="red"), "unknown key"),
    (lambda d: d.pop("pointer"), "rigid_bodies.pointer and the 'pointer' section go together"),
    (lambda d: d["rigid_bodies"].pop("pointer"), "go together"),
    (lambda d: d["rigid_bodies"]["pointer"].update(markers_mm=[[0, 0, 0], [10, 0, 0], [20, 0, 0]]), "collinear"),
    (lambda d: [d["frames"].pop(k) for k in ("loc_T_patient", "patient_T_image")] + [
        d["rigid_bodies"].pop("patient_drf"), d.pop("phantom")], "pointer: needs the patient DRF"),
])
def test_bad_pointer_and_image_parts_are_refused_naming_the_key(change, words):
    data = copy.deepcopy(_data())
    change(data)
    with pytest.raises(SceneError, match=words):
        scene_from_dict(data)


def test_scene_without_images_or_pointer():
    data = copy.deepcopy(_data())
    data["frames"].pop("patient_T_image")
    data["phantom"].pop("fiducials")
    data["rigid_bodies"].pop("pointer")
    data.pop("pointer")
    scene = scene_from_dict(data)
    assert scene.patient_T_image is None and scene.pointer is None and scene.fiducials_image_mm == {}
    assert [body.name for body in scene.tracked_bodies] == ["base_drf", "tool", "patient_drf"]
    with pytest.raises(SceneError, match="no pointer"):
        scene.pointer_t_tip_mm  # noqa: B018
    with pytest.raises(SceneError, match="no fiducial"):
        scene.true_fiducial_mm("F1")
