"""The node's glue without the middleware in the loop: the fast quaternion conversion, the
status (visibility, the predicted pose covariance, the noise figures), the ground-truth buffer
(validation, staleness, interpolation for a configured latency)."""

import dataclasses
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter

from targeting_core import se3
from targeting_core.contract import BASE_DRF, POINTER, TOOL, DrfVisibility
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix, seconds_to_stamp
from tracker_sim.hand import Hand, HandSettings
from tracker_sim.optotrak import Optotrak, PoseCovarianceCache, TrackerStream, predicted_pose_covariance
from tracker_sim.scene import load_scene
from tracker_sim.tracker_sim_node import (
    TrackerSimNode,
    fill_pose_stamped,
    fill_status,
    make_status,
    quat_xyzw,
)


def test_fast_quaternion_matches_se3():
    rng = np.random.default_rng(0)
    rotations = list(se3.so3_exp(rng.normal(size=(300, 3)) * 2.0))
    rotations += [np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    rotations += list(se3.axis_angle_rotation(rng.normal(size=(20, 3)), np.pi - 1e-7))
    for rot in rotations:
        np.testing.assert_allclose(quat_xyzw(se3.make_pose(rot)), se3.quat_from_matrix(rot), atol=1e-12)


def test_fill_pose_stamped_round_trip():
    pose = se3.se3_exp(np.array([0.1, -0.2, 1.9, 0.3, -2.0, 0.5]))
    msg = fill_pose_stamped(PoseStamped(), pose, seconds_to_stamp(12.5))
    np.testing.assert_allclose(pose_stamped_to_matrix(msg), pose, atol=1e-12)
    assert msg.header.stamp.sec == 12 and msg.header.stamp.nanosec == 500_000_000


def test_status_carries_the_noise_figures_and_each_fitted_pose_covariance():
    """One reused message over a stream at 400 Hz: the constant noise figures, the predicted
    covariance of each fitted DRF (row-major, from the markers used), zeros once the tool is
    hidden, and few recomputations for a still DRF (one per 0.2 s)."""
    scene = load_scene()
    tracker = dataclasses.replace(scene.tracker, noise_correlation_time_s=0.5, noise_correlated_fraction=0.5)
    stream = TrackerStream(Optotrak(scene.tracked_bodies, tracker, seed=2))
    covariances = PoseCovarianceCache(scene.tracked_bodies, tracker)
    msg = make_status(400.0, tracker)
    assert (msg.frame_rate_hz, msg.noise_correlation_time_s, msg.noise_correlated_fraction) == (400.0, 0.5, 0.5)
    assert not np.any(msg.tool.pose_covariance) and not np.any(msg.base_drf.pose_covariance)
    ready = scene.true_tracked_poses(scene.ready_base_T_tcp)
    for i in range(400):
        frame = stream.next_frame(10.0 + i / 400.0, ready)
        out = fill_status(msg, frame, seconds_to_stamp(frame.time_s), covariances)
    assert out is msg and msg.frame_number == 400 and msg.header.stamp.sec == 10
    assert msg.header.frame_id == "localizer" and (msg.base_drf.name, msg.tool.name) == ("base_drf", "tool")
    assert msg.patient_drf.name == "patient_drf"
    assert covariances.recomputed == 3 * 5  # three DRFs, 1 s of frames
    for drf, body, truth in ((msg.base_drf, scene.base_drf, ready[0]), (msg.tool, scene.tool, ready[1]),
                             (msg.patient_drf, scene.patient_drf, ready[2])):
        assert drf.status == DrfVisibility.OK and drf.visible and drf.markers_seen == 4
        expected = predicted_pose_covariance(body, truth, tracker)
        # The cached covariance was evaluated at a fitted pose, ~0.2 deg off the truth: that turns
        # the rotation block and shifts its small off-diagonal terms by ~3e-3 of the largest.
        np.testing.assert_allclose(np.reshape(drf.pose_covariance, (6, 6)), expected,
                                   rtol=0.02, atol=1e-2 * np.abs(expected).max())
    # 0.06-0.14 deg of rotation per axis and frame (0.2 deg in all); the drift leaves a frame's variance.
    sigma_deg = np.degrees(np.sqrt(np.diag(np.reshape(msg.tool.pose_covariance, (6, 6)))[3:]))
    assert np.all((0.06 < sigma_deg) & (sigma_deg < 0.14))
    hidden = scene.true_tracked_poses(scene.tool_tilted(scene.ready_base_T_tcp, 50.0))
    fill_status(msg, stream.next_frame(11.0, hidden), seconds_to_stamp(11.0), covariances)
    assert msg.tool.status == DrfVisibility.NOT_VISIBLE and not msg.tool.visible
    assert not np.any(msg.tool.pose_covariance) and np.any(msg.base_drf.pose_covariance)
    assert msg.patient_drf.visible and np.any(msg.patient_drf.pose_covariance)
    assert "visibility cone" in msg.tool.message and np.isnan(msg.tool.fit_rms_mm)
    # Without ground truth neither DRF has a covariance; the noise figures stay.
    fill_status(msg, stream.next_frame(11.1, None, "stale"), seconds_to_stamp(11.1), covariances)
    assert not np.any(msg.base_drf.pose_covariance) and msg.base_drf.message == "stale"
    assert msg.noise_correlated_fraction == 0.5 and msg.frame_rate_hz == 400.0


def test_status_carries_the_pointer_and_the_bodies_not_measured():
    """The pointer's status like a DRF's: fitted while the hand touches, NOT_VISIBLE with the
    hand's reason while it is away; without robot truth only the robot's DRFs lack a pose. A
    scene without a body reports it NOT_VISIBLE with no markers."""
    scene = load_scene()
    absent = make_status(100.0, scene.tracker, ("patient_drf", "pointer"))
    assert absent.pointer.name == "pointer" and absent.pointer.status == DrfVisibility.NOT_VISIBLE
    assert absent.pointer.markers_total == 0 and absent.pointer.message == "no pointer in the scene"
    msg = make_status(100.0, scene.tracker)
    assert msg.pointer.name == "pointer" and msg.pointer.status == DrfVisibility.OK and not msg.pointer.message
    stream = TrackerStream(Optotrak(scene.tracked_bodies, scene.tracker, seed=4))
    covariances = PoseCovarianceCache(scene.tracked_bodies, scene.tracker)
    touch = Hand(scene, HandSettings("touch", "F3", 0.2), seed=1)
    truth = scene.loc_T_patient @ touch.patient_T_pointer(2.0)
    frame = stream.next_frame(2.0, scene.true_tracked_poses(scene.ready_base_T_tcp, touch.patient_T_pointer(2.0)))
    fill_status(msg, frame, seconds_to_stamp(2.0), covariances)
    assert msg.pointer.status == DrfVisibility.OK and msg.pointer.visible and msg.pointer.markers_seen == 4
    assert np.any(msg.pointer.pose_covariance)
    error_mm, error_deg = se3.distance_mm_deg(truth, frame["pointer"].loc_T_body)
    assert error_mm < 0.5 and error_deg < 0.5

    away = Hand(scene, HandSettings())
    unmeasured = {BASE_DRF: (DrfVisibility.NO_GROUND_TRUTH, "stale"), TOOL: (DrfVisibility.NO_GROUND_TRUTH, "stale"),
                  POINTER: (DrfVisibility.NOT_VISIBLE, away.away_reason)}
    frame = stream.next_frame(2.01, scene.true_tracked_poses(None, away.patient_T_pointer(2.01)), "stale", unmeasured)
    fill_status(msg, frame, seconds_to_stamp(2.01), covariances)
    assert msg.pointer.status == DrfVisibility.NOT_VISIBLE and not msg.pointer.visible
    assert msg.pointer.message == away.away_reason and not np.any(msg.pointer.pose_covariance)
    assert msg.tool.status == msg.base_drf.status == DrfVisibility.NO_GROUND_TRUTH and msg.tool.message == "stale"
    assert msg.patient_drf.status == DrfVisibility.OK and msg.patient_drf.visible


def test_unmeasured_bodies_leave_the_others_measurements_unchanged():
    scene = load_scene()
    poses = scene.true_tracked_poses(scene.ready_base_T_tcp, Hand(scene, HandSettings("pivot")).patient_T_pointer(0.3))
    seen = Optotrak(scene.tracked_bodies, scene.tracker, seed=9).measure(poses, 0.0)
    hidden = Optotrak(scene.tracked_bodies, scene.tracker, seed=9).measure(
        poses, 0.0, {POINTER: (DrfVisibility.NOT_VISIBLE, "away")})
    assert seen[3].visible and hidden[3].loc_T_body is None and hidden[3].message == "away"
    for a, b in zip(seen[:3], hidden[:3], strict=True):
        np.testing.assert_array_equal(a.loc_T_body, b.loc_T_body)


@pytest.fixture
def make_node(ros):
    def make(**params):
        overrides = [Parameter(name, value=value) for name, value in params.items()]
        node = TrackerSimNode(context=ros.context, parameter_overrides=overrides)
        ros.add(node)
        return node
    return make


def _truth(pose, stamp_s, frame_id="lwr_base"):
    msg = matrix_to_pose_stamped(pose, frame_id, seconds_to_stamp(stamp_s))
    return msg


@pytest.mark.graph
def test_ground_truth_is_validated_and_goes_stale(make_node):
    node = make_node(frame_rate_hz=10.0, ground_truth_timeout_s=0.2)
    pose, reason = node._ground_truth_at(0.0)
    assert pose is None and "no ground truth received" in reason
    node._on_ground_truth(_truth(np.eye(4), 1.0, frame_id="world"))
    pose, reason = node._ground_truth_at(1.0)
    assert pose is None and "frame_id is 'world'" in reason
    bad = _truth(np.eye(4), 1.0)
    bad.pose.orientation.w = float("nan")
    node._on_ground_truth(bad)
    assert "NaN" in node._ground_truth_at(1.0)[1]
    ready = node.scene.ready_base_T_tcp
    node._on_ground_truth(_truth(ready, 1.0))
    pose, reason = node._ground_truth_at(1.0)
    np.testing.assert_allclose(pose, ready, atol=1e-12)
    assert reason == ""
    time.sleep(0.3)
    pose, reason = node._ground_truth_at(1.3)
    assert pose is None and "stale" in reason


@pytest.mark.graph
def test_latency_interpolates_the_ground_truth(make_node):
    node = make_node(frame_rate_hz=10.0, latency_ms=20.0, ground_truth_timeout_s=5.0)
    start = node.scene.ready_base_T_tcp
    moved = start @ se3.make_pose(se3.axis_angle_rotation([0.0, 1.0, 0.0], np.radians(2.0)), [0.002, 0.0, 0.0])
    node._on_ground_truth(_truth(start, 100.00))
    node._on_ground_truth(_truth(moved, 100.01))
    pose, _ = node._ground_truth_at(100.005)
    # Translation interpolated linearly, rotation along the geodesic (slerp).
    np.testing.assert_allclose(pose[:3, 3], 0.5 * (start[:3, 3] + moved[:3, 3]), atol=1e-12)
    halfway = start @ se3.power(se3.inverse(start) @ moved, 0.5)
    assert se3.rotation_angle_deg(se3.inverse(halfway)[:3, :3] @ pose[:3, :3]) < 1e-9
    # Before the buffered history: refused, not guessed; after it: the newest sample.
    assert node._ground_truth_at(99.9)[0] is None
    np.testing.assert_allclose(node._ground_truth_at(100.5)[0], moved)


@pytest.mark.graph
def test_hand_parameters_are_validated_and_swap_the_hand(make_node):
    node = make_node(frame_rate_hz=10.0)
    assert node._hand.mode == "away"
    refused = node.set_parameters([Parameter("hand_fiducial", value="F99")])[0]
    assert not refused.successful and "hand_fiducial 'F99' is not a fiducial of the scene" in refused.reason
    refused = node.set_parameters([Parameter("hand_mode", value="wave")])[0]
    assert not refused.successful and "hand_mode 'wave'" in refused.reason
    results = node.set_parameters([Parameter("hand_mode", value="touch"), Parameter("hand_fiducial", value="F3")])
    assert all(r.successful for r in results)
    assert node._hand.mode == "touch" and node._hand.settings.fiducial == "F3"
    np.testing.assert_allclose(node._hand.tip_place_mm, node.scene.true_fiducial_mm("F3"))
    assert node.get_parameter("hand_fiducial").value == "F3"
