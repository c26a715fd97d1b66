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
from targeting_core.contract import DrfVisibility
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix, seconds_to_stamp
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
        np.testing.assert_allclose(np.reshape(drf.pose_covariance, (6, 6)), expected,
                                   rtol=0.02, atol=1e-3 * np.abs(expected).max())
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
