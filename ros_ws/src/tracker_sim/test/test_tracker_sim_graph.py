"""The real /tracker_sim node across processes: 400 Hz frames with correct frame_id and
stamps; at 100 Hz, the pose stream stopping when the tool tilts out of view, and the
ground-truth watchdog (stale or rejected truth: no pose, NO_GROUND_TRUTH with the reason);
the status's noise figures and per-DRF pose covariances."""

import bisect
import threading
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from targeting_core import se3
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.msg import DrfStatus, TrackerStatus
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph

RATE_HZ = 400.0


def _ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class GroundTruth:
    """Publishes /lwr/ground_truth/tcp_pose at 100 Hz, as lwr_sim does; pose and frame
    are switchable, ``pose=None`` stops the stream."""

    def __init__(self, node, base_T_tcp):
        self.node, self.pose, self.frame_id = node, base_T_tcp, "lwr_base"
        self._lock = threading.Lock()
        self._pub = node.create_publisher(PoseStamped, "/lwr/ground_truth/tcp_pose", 10)
        node.create_timer(0.01, self._tick)

    def set(self, pose, frame_id="lwr_base"):
        with self._lock:
            self.pose, self.frame_id = pose, frame_id

    def _tick(self):
        with self._lock:
            if self.pose is None:
                return
            msg = matrix_to_pose_stamped(self.pose, self.frame_id, self.node.get_clock().now().to_msg())
        self._pub.publish(msg)


def _wait_status(ros, statuses, predicate, what, timeout=5.0):
    try:
        ros.wait_until(lambda: statuses and predicate(statuses[-1]), timeout=timeout, what=what)
    except TimeoutError as exc:
        raise AssertionError(f"{exc}; last status: {statuses[-1] if statuses else None}") from None


@pytest.fixture
def receiver(ros_domain):
    """A node in its own context on a single-threaded executor for the 400 Hz streams: the
    harness's multi-threaded executor is several times slower per message."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = Node("tracker_graph_receiver", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node
    executor.shutdown(timeout_sec=5.0)
    thread.join(timeout=5.0)
    node.destroy_node()
    context.try_shutdown()


def _start(ros, receiver, launch, rate_hz, **params):
    scene = load_scene()
    node = ros.node("tracker_graph_test")
    truth = GroundTruth(node, scene.ready_base_T_tcp)
    statuses = ros.collect(receiver, TrackerStatus, "/tracker/status", 100)
    tool = ros.collect(receiver, PoseStamped, "/tracker/tool/pose", qos_profile_sensor_data)
    base = ros.collect(receiver, PoseStamped, "/tracker/base_drf/pose", qos_profile_sensor_data)
    proc = launch("tracker_sim", "tracker_sim", params={"frame_rate_hz": rate_hz, "seed": 3,
                                                     "ground_truth_timeout_s": 0.5, **params})
    try:
        ros.wait_until(lambda: len(tool) > 20, timeout=30.0, what="tool poses")
    except TimeoutError as exc:
        raise AssertionError(f"{exc} ({len(statuses)} statuses received, last "
                             f"{statuses[-1].tool.message if statuses else None!r}); "
                             f"node log:\n{proc.log()[-1500:]}") from None
    return scene, truth, statuses, tool, base, proc


def test_tracker_node_at_400_hz_rate_frame_and_stamps(ros, receiver, launch):
    scene, truth, statuses, tool, base, proc = _start(ros, receiver, launch, RATE_HZ)
    ready = scene.ready_base_T_tcp
    for received in (statuses, tool, base):
        received.clear()
    time.sleep(2.5)  # by the clock, not by messages: a busy receiver here may miss many
    frames, tools, bases = list(statuses), list(tool), list(base)
    assert len(frames) > 20 and _ns(frames[-1]) - _ns(frames[0]) > 1.5e9

    # The node runs at its setting, measured on the measurement stamps and frame numbers (the
    # median over 0.5 s windows). The 2 % sustained-rate target is a speed figure and is shown
    # by bench/bench_tracker.py (make bench); here 10 % keeps a busy machine from deciding it,
    # while a node that cannot run at 400 Hz (or runs at another rate) still fails.
    stamps = np.array([_ns(s) for s in frames]) * 1e-9
    numbers = np.array([s.frame_number for s in frames])
    edges = np.arange(stamps[0], stamps[-1], 0.5)
    window_rates = []
    for start in edges[:-1]:
        inside = (stamps >= start) & (stamps < start + 0.5)
        if inside.sum() >= 2:
            first, last = np.flatnonzero(inside)[[0, -1]]
            window_rates.append((numbers[last] - numbers[first]) / (stamps[last] - stamps[first]))
    assert len(window_rates) >= 3
    assert float(np.median(window_rates)) == pytest.approx(RATE_HZ, rel=0.10)
    assert np.all(np.diff(numbers) >= 1) and np.all(np.diff(stamps) > 0)
    expected_frames = numbers[-1] - numbers[0] + 1
    # Frames arrive, each once (this test's Python receiver may miss some on a busy machine:
    # that is the receiver's doing; the rate above is the node's).
    assert len(frames) >= 0.1 * expected_frames and len(set(numbers.tolist())) == len(numbers)
    for s in frames:
        assert s.header.frame_id == "localizer"
        assert s.base_drf.status == DrfStatus.OK and s.tool.status == DrfStatus.OK
        assert s.tool.visible and s.tool.markers_seen == s.tool.markers_total == 4
        assert 0.0 < s.tool.fit_rms_mm < scene.tracker.max_marker_residual_mm
        assert s.frame_rate_hz == RATE_HZ and s.noise_correlation_time_s == s.noise_correlated_fraction == 0.0

    # Poses: frame localizer, stamped with the measurement time of a tracker frame.
    status_ns = [_ns(s) for s in frames]
    status_set = set(status_ns)

    def on_frame_grid(stamp_ns):
        """The pose's stamp is a frame's measurement time: a received status has it, or
        it falls in a gap of statuses this receiver missed."""
        i = bisect.bisect_left(status_ns, stamp_ns)
        if i < len(status_ns) and status_ns[i] == stamp_ns:
            return True
        return 0 < i < len(status_ns) and numbers[i] - numbers[i - 1] >= 2

    for poses, truth_pose in ((tools, scene.loc_T_tool(ready)), (bases, scene.loc_T_drf)):
        assert len(poses) >= 0.1 * expected_frames  # best effort: a busy receiver drops some
        assert all(p.header.frame_id == "localizer" for p in poses)
        inside = [p for p in poses if stamps[0] * 1e9 <= _ns(p) <= stamps[-1] * 1e9]
        assert inside and all(on_frame_grid(_ns(p)) for p in inside)
        assert sum(_ns(p) in status_set for p in inside) > 0.05 * len(inside)
        measured = np.array([pose_stamped_to_matrix(p, expected_frame="localizer") for p in poses])
        error_mm, error_deg = se3.distance_mm_deg(truth_pose, measured)
        assert error_mm.max() < 0.6 and error_deg.max() < 1.0
        assert 0.05 < np.sqrt(np.mean(error_mm ** 2)) < 0.2  # noisy, as the Certus is
    assert proc.returncode is None, proc.log()


def _check_pose_covariance(drf):
    """A fitted DRF's covariance at the ready pose: symmetric, positive semi-definite, about
    0.05/0.075 mm and 0.06-0.14 deg per axis (tracker_sim.optotrak.predicted_pose_covariance)."""
    cov = np.reshape(drf.pose_covariance, (6, 6))
    np.testing.assert_allclose(cov, cov.T, rtol=0.0, atol=1e-15 * np.abs(cov).max())
    assert np.linalg.eigvalsh(cov).min() > -1e-12 * np.abs(cov).max()
    sigma = np.sqrt(np.diag(cov))
    assert np.all((0.04e-3 < sigma[:3]) & (sigma[:3] < 0.09e-3)), sigma[:3]
    assert np.all((0.06 < np.degrees(sigma[3:])) & (np.degrees(sigma[3:]) < 0.14)), np.degrees(sigma[3:])


def test_tracker_node_visibility_and_ground_truth_watchdog(ros, receiver, launch):
    """Also: the status carries the noise figures as set, and a pose covariance exactly when a
    pose was fitted (zeros when hidden or without ground truth)."""
    scene, truth, statuses, tool, base, proc = _start(ros, receiver, launch, 100.0, noise_correlation_time_s=0.5,
                                                      noise_correlated_fraction=0.5)
    ready = scene.ready_base_T_tcp
    visible = [s for s in statuses if s.tool.status == DrfStatus.OK]
    assert visible
    for s in visible[-20:]:
        assert (s.frame_rate_hz, s.noise_correlation_time_s, s.noise_correlated_fraction) == (100.0, 0.5, 0.5)
        _check_pose_covariance(s.tool)
        _check_pose_covariance(s.base_drf)
    # Tilt the tool 50 deg away from the tracker: NOT_VISIBLE, no more tool poses.
    truth.set(scene.tool_tilted(ready, 50.0))
    _wait_status(ros, statuses, lambda s: s.tool.status == DrfStatus.NOT_VISIBLE, "tool NOT_VISIBLE")
    hidden_since = _ns(statuses[-1])
    count = len(statuses)
    ros.wait_until(lambda: len(statuses) > count + 30, timeout=5.0, what="frames while hidden")
    last = statuses[-1]
    assert not last.tool.visible and last.tool.markers_seen == 0 and np.isnan(last.tool.fit_rms_mm)
    assert "visibility cone" in last.tool.message
    assert last.base_drf.status == DrfStatus.OK
    assert not np.any(last.tool.pose_covariance)
    _check_pose_covariance(last.base_drf)
    assert not [p for p in tool if _ns(p) >= hidden_since]
    assert [p for p in base if _ns(p) >= hidden_since]

    # Ground truth with the wrong frame: rejected, then NO_GROUND_TRUTH saying why.
    truth.set(ready, frame_id="world")
    _wait_status(ros, statuses, lambda s: s.tool.status == DrfStatus.NO_GROUND_TRUTH,
                 "NO_GROUND_TRUTH after rejected truth")
    assert "frame_id is 'world'" in statuses[-1].tool.message
    # Back to good truth, then stop it: stale after the timeout, and no pose is repeated.
    truth.set(ready)
    _wait_status(ros, statuses, lambda s: s.tool.status == DrfStatus.OK, "tool OK again")
    truth.set(None)
    _wait_status(ros, statuses, lambda s: s.base_drf.status == DrfStatus.NO_GROUND_TRUTH,
                 "NO_GROUND_TRUTH after the truth stopped")
    stale_since = _ns(statuses[-1])
    count = len(statuses)
    ros.wait_until(lambda: len(statuses) > count + 20, timeout=5.0, what="frames without truth")
    assert "stale" in statuses[-1].base_drf.message and not statuses[-1].base_drf.visible
    assert not np.any(statuses[-1].base_drf.pose_covariance) and not np.any(statuses[-1].tool.pose_covariance)
    assert statuses[-1].noise_correlated_fraction == 0.5
    assert not [p for p in tool + base if _ns(p) >= stale_since]
    assert proc.returncode is None, proc.log()


def test_bad_scene_file_stops_the_node_with_a_message(launch, tmp_path):
    bad = tmp_path / "scene.yaml"
    bad.write_text("frames: {}\n")
    proc = launch("tracker_sim", "tracker_sim", params={"scene_file": str(bad)})
    proc.process.wait(30.0)
    assert proc.returncode == 2
    assert "cannot start" in proc.log() and "frames.loc_T_drf" in proc.log()


def test_fault_injection_parameters_reach_the_stream(ros, receiver, launch):
    """Dropouts (frame numbers skip), outliers (flagged in the status) and a freeze (the same
    frame repeated with new stamps) are driven by the node's parameters."""
    scene = load_scene()
    node = ros.node("tracker_fault_test")
    GroundTruth(node, scene.ready_base_T_tcp)
    statuses = ros.collect(receiver, TrackerStatus, "/tracker/status", 100)
    proc = launch("tracker_sim", "tracker_sim", params={
        "frame_rate_hz": 100.0, "seed": 5, "fault_dropout_probability": 0.3,
        "fault_outlier_probability": 0.1, "fault_freeze_after_s": 4.0, "fault_freeze_duration_s": 1.0})
    ros.wait_until(lambda: any(s.tool.status != DrfStatus.NO_GROUND_TRUTH for s in statuses),
                   timeout=30.0, what=f"frames with ground truth (log: {proc.log()[-500:]})")

    def freeze_over():
        numbers = [s.frame_number for s in list(statuses)]
        repeated = [i for i in range(1, len(numbers)) if numbers[i] == numbers[i - 1]]
        return repeated and numbers[-1] > numbers[repeated[-1]] + 20

    ros.wait_until(freeze_over, timeout=20.0, what="the freeze to come and go")
    frames = [s for s in statuses if s.tool.status != DrfStatus.NO_GROUND_TRUTH]
    numbers = np.array([s.frame_number for s in frames])
    steps = np.diff(numbers)
    # Outside the freeze a step of >= 2 means the frame after was dropped: expect ~30 %
    # (the receiver can only add losses). The freeze's zero steps must not dilute it.
    moving = steps[steps > 0]
    assert np.mean(moving >= 2) > 0.2, np.bincount(moving)
    assert any("rejected as outlier" in s.tool.message or "rejected as outlier" in s.base_drf.message
               for s in frames)
    # The freeze: one frame number repeated for about a second (100 frames), new stamps.
    repeats = np.flatnonzero(steps == 0)
    assert len(repeats) > 50
    frozen = [frames[i] for i in repeats]
    assert len({s.frame_number for s in frozen}) == 1
    assert len({_ns(s) for s in frozen}) == len(frozen)
    assert numbers[-1] > frozen[0].frame_number  # and the stream resumed
