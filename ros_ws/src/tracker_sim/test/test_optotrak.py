"""The marker-level tracker model: noise statistics, visibility, volume, outliers, the fit,
the stream faults and determinism."""

import dataclasses

import numpy as np
import pytest

from targeting_core import se3
from tracker_sim.optotrak import (
    FaultConfig, Optotrak, RigidBody, DrfVisibility, TrackerConfig, TrackerStream, fit_rigid,
    predicted_pose_covariance,
)
from tracker_sim.scene import load_scene


@pytest.fixture(scope="module")
def scene():
    return load_scene()


@pytest.fixture(scope="module")
def ready_poses(scene):
    return scene.true_body_poses(scene.ready_base_T_tcp)


def test_status_values_match_the_message_constants():
    from targeting_interfaces.msg import DrfStatus

    for status in DrfVisibility:
        assert getattr(DrfStatus, status.name) == status.value


# --------------------------------------------------------------------------- the fit

def test_fit_recovers_an_exact_pose_and_rejects_degenerate_sets():
    rng = np.random.default_rng(0)
    model = rng.normal(scale=0.05, size=(6, 5, 3))
    a_T_b = se3.se3_exp(rng.normal(size=(6, 6)))
    measured = se3.transform_points(a_T_b, model)
    pose, residual, ok = fit_rigid(model, measured)
    np.testing.assert_allclose(pose, a_T_b, atol=1e-12)
    assert residual.max() < 1e-12 and ok.all()
    # Weights select markers: a wildly wrong marker with weight 0 does not matter.
    measured[:, 0] += 1.0
    weights = np.ones((6, 5))
    weights[:, 0] = 0.0
    pose, residual, ok = fit_rigid(model, measured, weights)
    np.testing.assert_allclose(pose, a_T_b, atol=1e-12)
    assert ok.all() and np.all(residual[:, 0] > 0.5)
    # Fewer than three points, or collinear points: no pose.
    weights[:, 1:3] = 0.0
    assert not fit_rigid(model, measured, weights)[2].any()
    line = np.outer(np.arange(4.0), [0.01, 0.02, 0.0])
    assert not fit_rigid(line, line)[2]


def test_fit_never_returns_a_reflection():
    model = np.array([[0.0, 0, 0], [0.05, 0, 0], [0, 0.06, 0], [0.03, 0.02, 0]])
    mirrored = model * np.array([1.0, 1.0, -1.0]) + [0.0, 0.0, 2.0]  # planar: mirror = rotation
    pose, _, ok = fit_rigid(model, mirrored)
    assert ok and np.linalg.det(pose[:3, :3]) == pytest.approx(1.0)
    cloud = np.array([[0.0, 0, 0], [0.05, 0, 0], [0, 0.06, 0], [0, 0, 0.04]])
    pose, residual, ok = fit_rigid(cloud, cloud * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0) and residual.max() > 1e-3


# --------------------------------------------------------------------------- noise

def test_marker_noise_is_anisotropic_and_quantised(scene, ready_poses):
    tracker = Optotrak(scene.bodies, scene.tracker, seed=3)
    true = tracker.true_marker_positions(ready_poses)[1, :4]
    errors = np.array([tracker.measure(ready_poses)[1].marker_positions - true for _ in range(2000)])
    std_mm = errors.reshape(-1, 3).std(axis=0) * 1e3
    np.testing.assert_allclose(std_mm, [0.1, 0.1, 0.15], rtol=0.06)
    positions_um = tracker.measure(ready_poses)[1].marker_positions * 1e5  # units of 0.01 mm
    np.testing.assert_allclose(positions_um, np.round(positions_um), atol=1e-6)


def test_pose_noise_matches_marker_noise_propagated_through_the_fit(scene, ready_poses):
    """Over many frames of a static DRF, the spread of the fitted pose (body-frame twist of
    inv(true) @ measured) matches the linearised prediction, and the fit is unbiased."""
    tracker = Optotrak(scene.bodies, scene.tracker, seed=11)
    n = 3000
    frames = [tracker.measure(ready_poses) for _ in range(n)]
    for index, body in enumerate(scene.bodies):
        measured = np.array([f[index].loc_T_body for f in frames])
        error = se3.inverse(ready_poses[index]) @ measured
        twist = np.concatenate([error[:, :3, 3], se3.so3_log(error[:, :3, :3])], axis=1)
        predicted = np.sqrt(np.diag(predicted_pose_covariance(body, ready_poses[index], scene.tracker)))
        # Relative standard error of a std estimate is 1/sqrt(2n) = 1.3 %: 6 % is > 4 sigma.
        np.testing.assert_allclose(twist.std(axis=0), predicted, rtol=0.06, err_msg=body.name)
        assert np.all(np.abs(twist.mean(axis=0)) < 4.5 * predicted / np.sqrt(n)), body.name
        # And the figures quoted in the report are of this order (mm / deg, per frame).
        t_mm, r_deg = se3.distance_mm_deg(ready_poses[index], measured)
        assert 0.05 < np.sqrt(np.mean(t_mm ** 2)) < 0.2 and 0.05 < np.sqrt(np.mean(r_deg ** 2)) < 0.4


def test_noise_free_tracker_is_exact(scene, ready_poses):
    quiet = dataclasses.replace(scene.tracker, noise_lateral_mm=0.0, noise_depth_mm=0.0, resolution_mm=0.0)
    frame = Optotrak(scene.bodies, quiet).measure(ready_poses)
    for body, truth in zip(frame, ready_poses):
        np.testing.assert_allclose(body.loc_T_body, truth, atol=1e-12)
        assert body.fit_rms_mm < 1e-9


def test_same_seed_same_measurements(scene, ready_poses):
    def run(seed):
        tracker = Optotrak(scene.bodies, scene.tracker, seed=seed)
        return np.array([[b.loc_T_body for b in tracker.measure(ready_poses)] for _ in range(5)])

    np.testing.assert_array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


def test_enabling_a_fault_does_not_change_the_noise_sequence(scene, ready_poses):
    plain = Optotrak(scene.bodies, scene.tracker, seed=2).measure(ready_poses)
    faulty = Optotrak(scene.bodies, scene.tracker, FaultConfig(dropout_probability=0.5),
                      seed=2).measure(ready_poses)
    np.testing.assert_array_equal(plain[1].loc_T_body, faulty[1].loc_T_body)


# --------------------------------------------------------------------------- visibility

@pytest.mark.parametrize("azimuth_deg", [0.0, 90.0, 200.0])
def test_tilting_the_tool_past_the_cone_hides_it(scene, azimuth_deg):
    tracker = Optotrak(scene.bodies, scene.tracker, seed=0)
    statuses = []
    for angle in np.arange(0.0, 60.0, 0.5):
        tool = tracker.measure(scene.true_body_poses(
            scene.tool_tilted(scene.ready_base_T_tcp, angle, azimuth_deg)))[1]
        statuses.append(tool.status)
        if tool.status == DrfVisibility.NOT_VISIBLE:
            assert tool.loc_T_body is None and not tool.visible and tool.markers_seen == 0
            assert np.isnan(tool.fit_rms_mm) and "visibility cone" in tool.message
        else:
            assert tool.visible and tool.markers_seen >= 3
    angles = np.arange(0.0, 60.0, 0.5)
    first_lost = angles[statuses.index(DrfVisibility.NOT_VISIBLE)]
    assert 39.0 <= first_lost <= 45.0  # the markers vanish at about 42 deg of tilt
    # Once lost, it stays lost for larger tilts; before, it was fitted.
    assert all(s == DrfVisibility.NOT_VISIBLE for s in statuses[statuses.index(DrfVisibility.NOT_VISIBLE):])
    assert all(s in (DrfVisibility.OK, DrfVisibility.PARTIALLY_VISIBLE) for s in statuses[:statuses.index(DrfVisibility.NOT_VISIBLE)])
    assert statuses[0] == DrfVisibility.OK


def test_markers_facing_away_one_by_one_give_partial_visibility():
    # Markers with different emission axes: tilting loses them one after the other.
    normals = se3.axis_angle_rotation([[1.0, 0, 0]] * 4, np.radians([0.0, 10.0, 20.0, 30.0])) @ [0, 0, -1.0]
    body = RigidBody("probe", np.array([[0.0, 0, 0], [0.06, 0, 0], [0.0, 0.07, 0], [0.05, 0.08, 0]]), normals)
    tracker = Optotrak([body], TrackerConfig(visibility_cone_deg=35.0))
    loc_T_body = se3.make_pose(None, [0.0, 0.0, 2.0])
    result = tracker.measure([loc_T_body])[0]
    assert result.status == DrfVisibility.OK and result.markers_seen == 4
    tilted = se3.make_pose(se3.axis_angle_rotation([1.0, 0, 0], np.radians(10.0)), [0.0, 0.0, 2.0])
    result = tracker.measure([tilted])[0]
    assert result.status == DrfVisibility.PARTIALLY_VISIBLE and result.markers_seen == 3
    assert result.visible and "1 of 4 markers face away" in result.message
    assert list(result.marker_used) == [True, True, True, False]
    assert np.all(np.isnan(result.marker_positions[3]))


def test_leaving_the_measurement_volume(scene):
    tracker = Optotrak(scene.bodies, scene.tracker)
    loc_T_tool = scene.loc_T_tool(scene.ready_base_T_tcp)
    volume = scene.tracker.volume
    for depth, words in ((volume.near_m - 0.3, "near limit"), (volume.far_m + 0.5, "far limit")):
        moved = loc_T_tool.copy()
        moved[:3, 3] *= depth / np.linalg.norm(moved[:3, 3])  # along the line of sight
        tool = tracker.measure([scene.loc_T_drf, moved])[1]
        assert tool.status == DrfVisibility.OUT_OF_VOLUME and tool.loc_T_body is None
        assert words in tool.message
    sideways = loc_T_tool.copy()
    sideways[0, 3] = sideways[2, 3] * np.tan(np.radians(volume.half_angle_horizontal_deg + 3.0))
    tool = tracker.measure([scene.loc_T_drf, sideways])[1]
    assert tool.status == DrfVisibility.OUT_OF_VOLUME and "off-axis horizontally" in tool.message


# --------------------------------------------------------------------------- outliers

def test_outliers_are_rejected_or_flagged(scene, ready_poses):
    faults = FaultConfig(outlier_probability=0.05)  # reflections 5-50 mm from the marker
    tracker = Optotrak(scene.bodies, scene.tracker, faults, seed=8)
    flagged = fitted_after_rejection = refused = 0
    for _ in range(1500):
        for body, truth in zip(tracker.measure(ready_poses), ready_poses):
            if "outlier" in body.message:
                flagged += 1
                if body.visible:
                    fitted_after_rejection += 1
                    assert body.status == DrfVisibility.PARTIALLY_VISIBLE and body.markers_seen == 3
                else:
                    refused += 1
                    assert body.status == DrfVisibility.NOT_VISIBLE
            if body.visible:
                # No fitted pose is dragged off by a reflection: a 5 mm outlier kept in a
                # four-marker fit would shift it by about 1 mm.
                error_mm, _ = se3.distance_mm_deg(truth, body.loc_T_body)
                assert error_mm < 0.6
                assert body.fit_rms_mm < scene.tracker.max_marker_residual_mm
    # About 1 - 0.95^4 = 19 % of body frames carry an outlier.
    assert 400 < flagged < 750 and fitted_after_rejection > 0.8 * flagged and refused > 0


def test_two_outliers_in_three_markers_cannot_be_fitted():
    body = RigidBody("tri", np.array([[0.0, 0, 0], [0.06, 0, 0], [0.0, 0.07, 0]]), [0, 0, -1.0])
    tracker = Optotrak([body], TrackerConfig(noise_lateral_mm=0.0, noise_depth_mm=0.0),
                       FaultConfig(outlier_probability=1.0, outlier_min_mm=10.0, outlier_max_mm=10.0))
    result = tracker.measure([se3.make_pose(None, [0.0, 0.0, 2.0])])[0]
    assert result.status == DrfVisibility.NOT_VISIBLE and "do not fit the rigid body" in result.message


# --------------------------------------------------------------------------- the stream

def test_stream_without_ground_truth_reports_why(scene):
    stream = TrackerStream(Optotrak(scene.bodies, scene.tracker))
    frame = stream.next_frame(0.0, None, "ground truth is stale")
    assert frame.frame_number == 1
    for body in frame.bodies:
        assert body.status == DrfVisibility.NO_GROUND_TRUTH and body.loc_T_body is None
        assert body.message == "ground truth is stale" and np.isnan(body.fit_rms_mm)


def test_dropouts_skip_frame_numbers(scene, ready_poses):
    stream = TrackerStream(Optotrak(scene.bodies, scene.tracker, FaultConfig(dropout_probability=0.2), seed=5))
    frames = [stream.next_frame(i * 0.01, ready_poses) for i in range(2000)]
    delivered = [f for f in frames if f is not None]
    assert 0.16 < 1.0 - len(delivered) / len(frames) < 0.24
    numbers = [f.frame_number for f in delivered]
    assert numbers == sorted(set(numbers)) and numbers[-1] == 2000


def test_freeze_repeats_the_last_frame_then_resumes(scene, ready_poses):
    faults = FaultConfig(freeze_after_s=0.5, freeze_duration_s=0.3)
    stream = TrackerStream(Optotrak(scene.bodies, scene.tracker, faults, seed=1))
    frames = [stream.next_frame(t, ready_poses) for t in np.arange(0.0, 1.2, 0.01)]
    frozen = [f for f in frames if f.frozen]
    assert 28 <= len(frozen) <= 31
    first = frozen[0]
    assert all(f.frame_number == first.frame_number for f in frozen)
    assert all(np.array_equal(f["tool"].loc_T_body, first["tool"].loc_T_body) for f in frozen)
    after = frames[max(i for i, f in enumerate(frames) if f.frozen) + 1]
    assert not after.frozen and after.frame_number == first.frame_number + 1
    assert not np.array_equal(after["tool"].loc_T_body, first["tool"].loc_T_body)


def test_bad_configurations_are_rejected():
    with pytest.raises(ValueError, match="visibility_cone_deg"):
        TrackerConfig(visibility_cone_deg=0.0)
    with pytest.raises(ValueError, match="dropout_probability"):
        FaultConfig(dropout_probability=1.5)
    with pytest.raises(ValueError, match="outlier_min_mm"):
        FaultConfig(outlier_min_mm=10.0, outlier_max_mm=5.0)
    body = RigidBody("b", np.eye(3) * 0.05, [0, 0, 1.0])
    tracker = Optotrak([body])
    with pytest.raises(ValueError, match="finite"):
        tracker.measure([np.full((4, 4), np.nan)])
    with pytest.raises(ValueError, match="expected 1 poses"):
        tracker.measure(np.stack([np.eye(4)] * 2))
