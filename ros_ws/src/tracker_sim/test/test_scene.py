"""The default scene is physically consistent with the shared cell layout, and bad scene
files are rejected with messages that name the offending key."""

import itertools

import numpy as np
import pytest
import yaml

from targeting_core import se3
from targeting_core.contract import DrfVisibility
from tracker_sim.optotrak import Optotrak
from tracker_sim.scene import SceneError, default_scene_path, load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene()


def test_default_path_is_the_package_config():
    path = default_scene_path()
    assert path.name == "scene.yaml" and path.parent.name == "config"
    assert load_scene(path).path == path


def test_ground_truth_transforms_are_rigid_and_plausible(scene):
    for name in ("loc_T_drf", "drf_T_base", "tcp_T_tool"):
        se3.validate_pose(getattr(scene, name), name=name)
    # Base DRF about 2 m in front of the tracker, inside the volume.
    assert 1.8 < np.linalg.norm(scene.loc_T_drf[:3, 3]) < 3.0
    # X: the tool DRF about 0.1 m from the flange, genuinely rotated.
    assert 0.08 < np.linalg.norm(scene.tcp_T_tool[:3, 3]) < 0.12
    for pose in (scene.tcp_T_tool, scene.drf_T_base):
        assert 30.0 < se3.rotation_angle_deg(pose) < 170.0
    # The tracker stands about 2 m in front of the robot base (+x), about 1 m up.
    base_T_loc = se3.inverse(scene.loc_T_base)
    camera = base_T_loc[:3, 3]
    assert 1.8 < camera[0] < 2.8 and 0.7 < camera[2] < 1.3


def test_marker_layouts_are_non_symmetric_with_realistic_spacings(scene):
    for body in scene.bodies:
        assert body.marker_count >= 4
        distances_mm = body.marker_distances() * 1e3
        assert distances_mm.min() >= 50.0 and distances_mm.max() <= 100.0
        # Distinct pairwise distances: the marker correspondence is unambiguous.
        assert np.diff(distances_mm).min() > 2.0


def test_scene_api_composes_the_true_tool_pose(scene):
    rng = np.random.default_rng(0)
    base_T_tcp = se3.se3_exp(rng.normal(scale=0.3, size=(5, 6)))
    expected = scene.loc_T_drf @ scene.drf_T_base @ base_T_tcp @ scene.tcp_T_tool
    np.testing.assert_allclose(scene.loc_T_tool(base_T_tcp), expected, atol=1e-12)
    np.testing.assert_allclose(scene.drf_T_tool(base_T_tcp),
                               scene.drf_T_base @ base_T_tcp @ scene.tcp_T_tool, atol=1e-12)
    poses = scene.true_body_poses(base_T_tcp[0])
    assert poses.shape == (2, 4, 4)
    np.testing.assert_allclose(poses[0], scene.loc_T_drf)


def test_tool_faces_the_tracker_at_the_ready_pose(scene):
    ready = scene.ready_base_T_tcp
    assert ready is not None
    np.testing.assert_allclose(ready[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)  # flange z down
    loc_T_tool = scene.loc_T_tool(ready)
    sight = -loc_T_tool[:3, 3] / np.linalg.norm(loc_T_tool[:3, 3])
    assert np.degrees(np.arccos(np.clip(loc_T_tool[:3, 2] @ sight, -1.0, 1.0))) < 15.0
    frame = Optotrak(scene.bodies, scene.tracker).measure(scene.true_body_poses(ready))
    assert [b.status for b in frame] == [DrfVisibility.OK, DrfVisibility.OK]


def test_tool_fully_visible_over_the_seeg_target_region(scene):
    """Flange within x 0.45..0.65, y -0.15..0.15, z 0.35..0.50 m, tool axis tilted up to 20 deg
    from vertical (and turned up to 10 deg about it): every marker of both DRFs is seen."""
    rng = np.random.default_rng(1)
    tracker = Optotrak(scene.bodies, scene.tracker)
    ready_rot = scene.ready_base_T_tcp[:3, :3]
    for _ in range(300):
        position = rng.uniform([0.45, -0.15, 0.35], [0.65, 0.15, 0.50])
        tilt_axis = np.r_[rng.normal(size=2), 0.0]
        tilt = se3.axis_angle_rotation(tilt_axis, np.radians(rng.uniform(0.0, 20.0)))
        spin = se3.axis_angle_rotation([0.0, 0.0, 1.0], np.radians(rng.uniform(-10.0, 10.0)))
        base_T_tcp = se3.make_pose(tilt @ ready_rot @ spin, position)
        frame = tracker.measure(scene.true_body_poses(base_T_tcp))
        assert [b.status for b in frame] == [DrfVisibility.OK, DrfVisibility.OK], [b.message for b in frame]


def test_tool_tilted_rotates_about_the_tool_origin(scene):
    ready = scene.ready_base_T_tcp
    for angle, azimuth in itertools.product((10.0, 42.0), (0.0, 135.0)):
        tilted = scene.tool_tilted(ready, angle, azimuth)
        before, after = scene.loc_T_tool(ready), scene.loc_T_tool(tilted)
        np.testing.assert_allclose(after[:3, 3], before[:3, 3], atol=1e-12)
        assert se3.rotation_angle_deg(se3.inverse(before) @ after) == pytest.approx(angle)


def _write(tmp_path, data):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["frames"].pop("tcp_T_tool"), "frames.tcp_T_tool"),
    (lambda d: d["frames"]["loc_T_drf"].update(orientation=[0.0, 0.0, 0.0, 2.0]), "unit quaternion"),
    (lambda d: d["frames"]["drf_T_base"].update(position=[0.0, float("nan"), 0.0]), "not finite"),
    (lambda d: d["rigid_bodies"]["tool"].update(markers_mm=[[0, 0, 0], [10, 0, 0], [20, 0, 0]]), "collinear"),
    (lambda d: d["rigid_bodies"]["tool"].update(markers_mm=[[0, 0, 0], [10, 0, 0]]), "n >= 3"),
    (lambda d: d["tracker"].update(noise_depth_mm=-1.0), "noise_depth_mm"),
    (lambda d: d["tracker"].update(nosie_lateral_mm=0.1), "nosie_lateral_mm"),
    (lambda d: d["tracker"]["volume"].update(near_m=7.0), "near_m"),
    (lambda d: d["tracker"].update(noise_correlated_fraction=1.2), "noise_correlated_fraction"),
    (lambda d: d["tracker"].update(noise_correlation_time_s=-0.5), "noise_correlation_time_s"),
])
def test_bad_scene_files_are_rejected_with_the_key(tmp_path, edit, message):
    data = yaml.safe_load(default_scene_path().read_text())
    edit(data)
    with pytest.raises(SceneError, match=message):
        load_scene(_write(tmp_path, data))


def test_the_noise_drift_is_off_by_default_and_set_by_the_scene_file(scene, tmp_path):
    assert scene.tracker.noise_correlation_time_s == 0.0 and scene.tracker.noise_correlated_fraction == 0.0
    assert not scene.tracker.drifts
    data = yaml.safe_load(default_scene_path().read_text())
    data["tracker"].update(noise_correlation_time_s=0.5, noise_correlated_fraction=0.25)
    tracker = load_scene(_write(tmp_path, data)).tracker
    assert (tracker.noise_correlation_time_s, tracker.noise_correlated_fraction) == (0.5, 0.25) and tracker.drifts
    del data["tracker"]["noise_correlation_time_s"], data["tracker"]["noise_correlated_fraction"]
    assert not load_scene(_write(tmp_path, data)).tracker.drifts


def test_unreadable_or_empty_files(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.yaml")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(SceneError, match="mapping"):
        load_scene(empty)
    broken = tmp_path / "broken.yaml"
    broken.write_text("frames: [unclosed")
    with pytest.raises(SceneError, match="not valid YAML"):
        load_scene(broken)
