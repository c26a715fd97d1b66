"""The default scene's patient side: the patient DRF on the head clamp and the phantom head,
and the true tool's guide (tracker_sim.scene)."""

import copy

import numpy as np
import pytest
import yaml

from targeting_core import se3
from targeting_core.line import load_tool_definition
from tracker_sim.optotrak import Optotrak
from tracker_sim.scene import SceneError, default_scene_path, load_scene, scene_from_dict


def test_patient_drf_and_phantom_in_view_and_under_the_tool():
    scene = load_scene()
    assert [b.name for b in scene.tracked_bodies] == ["base_drf", "tool", "patient_drf", "pointer"]
    frame = Optotrak(scene.tracked_bodies, scene.tracker, seed=0).measure(
        scene.true_tracked_poses(scene.ready_base_T_tcp))
    assert all(body.visible and body.markers_seen == 4 for body in frame[:3])
    assert not frame[3].visible  # no pointer pose given: it stands in UNKNOWN_POSE, never in view
    base_T_patient = se3.inverse(scene.loc_T_base) @ scene.loc_T_patient
    center_base = base_T_patient[:3, :3] @ scene.phantom.center + base_T_patient[:3, 3]
    np.testing.assert_allclose(center_base, [0.60, 0.0, 0.10], atol=1e-5)
    assert scene.phantom.radius_m == pytest.approx(0.09)
    # The guide's tip at the ready pose is above the head, on the flange axis.
    tip_base = se3.inverse(scene.loc_T_base) @ scene.loc_T_tip(scene.ready_base_T_tcp)
    np.testing.assert_allclose(tip_base[:3, 3], scene.ready_base_T_tcp[:3, 3] + [0, 0, -0.16], atol=1e-6)
    assert np.linalg.norm(tip_base[:3, 3] - center_base) > scene.phantom.radius_m + 0.05


def test_true_guide_is_the_default_tools():
    scene = load_scene()
    np.testing.assert_allclose(scene.tool_T_tip, load_tool_definition().tool_T_tip, atol=1e-12)
    patient_T_tip = scene.patient_T_tip(scene.ready_base_T_tcp)
    np.testing.assert_allclose(scene.loc_T_patient @ patient_T_tip, scene.loc_T_tip(scene.ready_base_T_tcp),
                               atol=1e-12)
    np.testing.assert_allclose(scene.frame_T_loc("patient_drf"), se3.inverse(scene.loc_T_patient))


def _data():
    return yaml.safe_load(default_scene_path().read_text())


@pytest.mark.parametrize("change, words", [
    (lambda d: d["frames"].pop("loc_T_patient"), "patient_T_image needs frames.loc_T_patient"),
    (lambda d: [d["frames"].pop(k) for k in ("loc_T_patient", "patient_T_image")],
     "phantom: needs frames.loc_T_patient"),
    (lambda d: d["rigid_bodies"].pop("patient_drf"), "go together"),
    (lambda d: d["phantom"].update(radius_mm=0.0), "radius_mm > 0"),
    (lambda d: d["phantom"].update(colour=1), "unknown key"),
])
def test_bad_patient_sides(change, words):
    data = copy.deepcopy(_data())
    change(data)
    with pytest.raises(SceneError, match=words):
        scene_from_dict(data)


def test_scene_without_patient_tracks_two_bodies():
    data = copy.deepcopy(_data())
    for key, sub in (("frames", "loc_T_patient"), ("frames", "patient_T_image"), ("rigid_bodies", "patient_drf"),
                     ("rigid_bodies", "pointer")):
        data[key].pop(sub)
    data.pop("phantom")
    data.pop("pointer")
    scene = scene_from_dict(data)
    assert len(scene.tracked_bodies) == 2 and scene.true_tracked_poses(scene.ready_base_T_tcp).shape == (2, 4, 4)
    with pytest.raises(SceneError, match="no patient"):
        scene.patient_T_tip(scene.ready_base_T_tcp)
