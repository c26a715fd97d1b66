"""Check that the running tracker agrees with the ground truth (one command).

With ``/lwr_sim`` and ``/tracker_sim`` running::

    scripts/ros python -m tracker_sim.check [--frames 500] [--scene FILE] [--tour N]

subscribes to ``/lwr/ground_truth/tcp_pose``, the tracker's pose topics and
``/tracker/status``, pairs every tracker pose with the ground truth it was measured from (the
newest true flange pose stamped at or before it) and compares ``loc_T_tool`` with the true
``loc_T_drf @ drf_T_base @ base_T_tcp @ tcp_T_tool`` (and ``loc_T_drf`` with the scene's); with a
patient in the scene ``loc_T_patient`` with the scene's, and while the simulated hand shows the
pointer, ``loc_T_pointer`` with ``loc_T_patient @ patient_T_pointer(stamp)`` of the hand that
``/tracker_sim``'s ``hand_*`` parameters and ``seed`` describe (hold them still during the
check). It prints the per-frame error (mean, std, RMS and
max; translation mm, rotation deg), the error of 50-frame averages, the fit's predicted
per-frame noise, the frame rate and the publication latency, and exits 0 when the
tracker agrees with the truth within its noise (1 if not, 2 if the streams are missing).
Frames taken while the robot moves are skipped (the truth is sampled at 100 Hz).
``--tour N`` then moves the robot through N random SEEG-like flange poses with
``/lwr/move_to_pose`` and back to the ready pose, reporting the tool's status at each stop
(exit 1 unless the tool was fully visible everywhere).
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import sys
import threading
import time

import numpy as np

from targeting_core import contract

AVERAGE_FRAMES = 50
ROBOT_FREE = (contract.PATIENT_DRF, contract.POINTER)
"""Bodies whose truth needs no robot pose: compared whenever their poses arrive."""
POSE_TOPICS = {"tool": contract.TRACKER_TOOL_POSE, "base_drf": contract.TRACKER_BASE_DRF_POSE,
               contract.PATIENT_DRF: contract.TRACKER_PATIENT_DRF_POSE, contract.POINTER: contract.TRACKER_POINTER_POSE}


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def mean_sd_factor(status) -> float:
    """How much less a mean of AVERAGE_FRAMES consecutive frames scatters than one frame
    (1/sqrt(50) for white noise), from the noise figures the tracker's status states."""
    from targeting_core.measurement import FrameNoise

    if status is None or status.frame_rate_hz <= 0.0:
        return 1.0 / np.sqrt(AVERAGE_FRAMES)
    noise = FrameNoise(np.eye(6), 1.0 / status.frame_rate_hz, status.noise_correlation_time_s,
                       status.noise_correlated_fraction)
    return float(np.sqrt(noise.variance_factor(AVERAGE_FRAMES)))


def summarise(name: str, loc_T_expected: np.ndarray, loc_T_measured: np.ndarray,
              predicted_rms: tuple[float, float], mean_factor: float = 1.0 / np.sqrt(AVERAGE_FRAMES)
              ) -> tuple[list[str], bool]:
    """Report lines for one DRF and whether it agrees with the truth within the noise;
    ``mean_factor`` is :func:`mean_sd_factor`."""
    from targeting_core import se3

    t_mm, r_deg = se3.distance_mm_deg(loc_T_expected, loc_T_measured)
    rms_mm, rms_deg = np.sqrt(np.mean(t_mm ** 2)), np.sqrt(np.mean(r_deg ** 2))
    lines = [f"{name}: {len(t_mm)} frames compared",
             f"  per frame      translation {t_mm.mean():.4f} +- {t_mm.std():.4f} mm (RMS {rms_mm:.4f}, "
             f"max {t_mm.max():.4f}); rotation {r_deg.mean():.4f} +- {r_deg.std():.4f} deg "
             f"(RMS {rms_deg:.4f}, max {r_deg.max():.4f})",
             f"  predicted      translation RMS {predicted_rms[0]:.4f} mm, rotation RMS {predicted_rms[1]:.4f} deg "
             f"(marker noise propagated through the fit)"]
    # Average the error poses inv(expected) @ measured in blocks: valid while the robot moves too.
    error = se3.inverse(loc_T_expected) @ loc_T_measured
    blocks = len(error) // AVERAGE_FRAMES
    ok = bool(len(t_mm)) and rms_mm < 2.0 * predicted_rms[0] and rms_deg < 2.0 * predicted_rms[1]
    if blocks:
        averaged = se3.average_poses(error[: blocks * AVERAGE_FRAMES].reshape(blocks, AVERAGE_FRAMES, 4, 4))
        at_mm, ar_deg = se3.distance_mm_deg(averaged)
        lines.append(f"  {AVERAGE_FRAMES}-frame mean translation {at_mm.mean():.4f} mm (max {at_mm.max():.4f}); "
                     f"rotation {ar_deg.mean():.4f} deg (max {ar_deg.max():.4f}) over {blocks} blocks")
        # An average of 50 white frames is ~7x closer than one frame (less when the noise
        # drifts); a bias would show here.
        ok = ok and at_mm.max() < 5.0 * predicted_rms[0] * mean_factor + 0.01 \
            and ar_deg.max() < 5.0 * predicted_rms[1] * mean_factor + 0.002
    return lines, ok


def _predicted_rms(body, loc_T_body, tracker) -> tuple[float, float]:
    from tracker_sim.pose_fit import predicted_pose_covariance

    cov = predicted_pose_covariance(body, loc_T_body, tracker)
    return (float(np.sqrt(np.trace(cov[:3, :3]))) * 1e3,
            float(np.degrees(np.sqrt(np.trace(cov[3:, 3:])))))


@dataclasses.dataclass
class _Streams:
    """What the check received: the true flange poses (stamps [s] and ``base_T_tcp``), the DRF
    poses by name as ``(stamp, arrival, frame_id, loc_T_body)`` and the tracker statuses."""

    truth_stamps: list[float] = dataclasses.field(default_factory=list)
    truth_poses: list[np.ndarray] = dataclasses.field(default_factory=list)
    received: dict[str, list] = dataclasses.field(default_factory=lambda: {name: [] for name in POSE_TOPICS})
    statuses: list = dataclasses.field(default_factory=list)
    hand: object = None
    """The simulated hand as /tracker_sim's parameters describe it (None: not asked or no pointer)."""


def main(argv: list[str] | None = None) -> int:
    args = _arguments(argv)
    from tracker_sim.scene import load_scene

    scene = load_scene(args.scene or None)
    streams, tour_ok = _listen(scene, args)
    print(f"tracker_sim.check: scene {scene.path}")
    if streams.statuses:
        _print_status(streams.statuses)
    if not streams.truth_stamps or not streams.received["tool"]:
        print("no ground truth or no tool poses received: are lwr_sim and tracker_sim running "
              "(same ROS_DOMAIN_ID), and is the tool visible?", file=sys.stderr)
        return 2

    all_ok = True
    for name in POSE_TOPICS:
        if name in ROBOT_FREE and not streams.received[name]:
            if getattr(scene, name) is not None:
                print(f"{name}: no poses received" + (f" ({streams.hand.describe()})" if streams.hand else ""))
            continue
        lines, ok = _compare(name, scene, streams, args.frames)
        print("\n".join(lines))
        all_ok = all_ok and ok
    print("AGREES with ground truth within the noise" if all_ok else "DISAGREES with ground truth")
    if args.tour > 0:
        print("tour: the tool was visible at every pose" if tour_ok else "tour: the tool was NOT visible everywhere")
    return 0 if all_ok and tour_ok else 1


def _arguments(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m tracker_sim.check", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=500, help="tool poses to compare (default 500)")
    parser.add_argument("--timeout", type=float, default=30.0, help="give up after this many seconds")
    parser.add_argument("--scene", default="", help="scene file the tracker runs with (default: the installed one)")
    parser.add_argument("--tour", type=int, default=0, metavar="N",
                        help="afterwards, move the robot (/lwr/move_to_pose) through N random SEEG-like "
                             "flange poses and report the tool's visibility at each, then back")
    return parser.parse_args(argv)


def _listen(scene, args: argparse.Namespace) -> tuple[_Streams, bool]:
    """Receive ``args.frames`` tool poses (or until the timeout), then tour if asked. The DRF
    poses returned are those before the tour; the ground truth runs on through it."""
    from geometry_msgs.msg import PoseStamped

    from targeting_core.ros_client import GraphClient
    from targeting_core.ros_conversions import pose_stamped_to_matrix
    from targeting_interfaces.msg import TrackerStatus

    streams = _Streams()
    lock = threading.Lock()
    tour_ok = True
    with GraphClient("tracker_sim_check", num_threads=1, polled=False) as client:

        def on_truth(msg):
            with lock:
                stamp = _stamp(msg)
                if streams.truth_stamps and stamp < streams.truth_stamps[-1]:
                    streams.truth_stamps.clear()
                    streams.truth_poses.clear()
                streams.truth_stamps.append(stamp)
                streams.truth_poses.append(pose_stamped_to_matrix(msg, expected_frame=contract.LWR_BASE))

        def on_pose(name):
            def callback(msg):
                arrival = client.node.get_clock().now().nanoseconds * 1e-9
                with lock:
                    streams.received[name].append((_stamp(msg), arrival, msg.header.frame_id,
                                                   pose_stamped_to_matrix(msg)))
            return callback

        client.subscribe(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE, on_truth, contract.SENSOR_DATA)
        for name, topic in POSE_TOPICS.items():
            client.subscribe(PoseStamped, topic, on_pose(name))
        if scene.pointer is not None:
            streams.hand = _hand_of_node(client, scene)
        client.subscribe(TrackerStatus, contract.TRACKER_STATUS, streams.statuses.append, 50)  # reliable, as published
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            with lock:
                if len(streams.received["tool"]) >= args.frames + 5:
                    break
            time.sleep(0.05)
        with lock:
            snapshot = {name: list(values) for name, values in streams.received.items()}
        if args.tour > 0:
            tour_ok = _tour(client, scene, args.tour, lock, streams.received, streams.statuses)
    return dataclasses.replace(streams, received=snapshot), tour_ok


def _hand_of_node(client, scene):
    """The :class:`tracker_sim.hand.Hand` that /tracker_sim's ``hand_*`` parameters and seed make."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters

    from tracker_sim.hand import Hand, HandSettings

    names = [f"hand_{field.name}" for field in dataclasses.fields(HandSettings)]
    service = contract.set_parameters_service("tracker_sim").replace("/set_parameters", "/get_parameters")
    response = client.call(GetParameters, service, GetParameters.Request(names=[*names, "seed"]))
    fields = {ParameterType.PARAMETER_STRING: "string_value", ParameterType.PARAMETER_DOUBLE: "double_value",
              ParameterType.PARAMETER_INTEGER: "integer_value"}
    values = [getattr(value, fields[value.type]) for value in response.values]
    settings = HandSettings(**{name.removeprefix("hand_"): value
                               for name, value in zip(names, values[:-1], strict=True)})
    return Hand(scene, settings, values[-1])


def _print_status(statuses: list) -> None:
    """The last status per DRF, the noise it states, and the frame rate over the statuses."""
    last = statuses[-1]
    for drf in (last.base_drf, last.tool, last.patient_drf, last.pointer):
        print(f"  status {drf.name}: {drf.status} visible={drf.visible} markers {drf.markers_seen}/"
              f"{drf.markers_total} fit RMS {drf.fit_rms_mm:.3f} mm {drf.message}")
    print(f"  noise          {last.noise_correlated_fraction:g} of the marker noise variance drifting "
          f"(correlation time {last.noise_correlation_time_s:g} s) at {last.frame_rate_hz:g} Hz: a "
          f"{AVERAGE_FRAMES}-frame mean scatters {mean_sd_factor(last):.3f} times one frame")
    stamps = np.array([_stamp(s) for s in statuses])
    numbers = np.array([s.frame_number for s in statuses])
    if len(stamps) > 1 and stamps[-1] > stamps[0]:
        span = stamps[-1] - stamps[0]
        print(f"  frame rate {(numbers[-1] - numbers[0]) / span:.1f} Hz by frame numbers "
              f"over {span:.2f} s; {len(statuses)} status messages received "
              f"({(len(stamps) - 1) / span:.1f} Hz)")


def _compare(name: str, scene, streams: _Streams, frames: int) -> tuple[list[str], bool]:
    """Report lines for one DRF's first ``frames`` poses against the truth, and whether it agrees."""
    lines = []
    bad_frames = {r[2] for r in streams.received[name]} - {contract.LOCALIZER}
    if bad_frames:
        lines.append(f"  {name}: wrong frame_id(s) {sorted(bad_frames)}")
    pairs = _pair_with_truth(name, scene, streams, frames)
    if not pairs.expected:
        lines.append(f"  {name}: no frames to compare ({pairs.skipped} skipped while the robot moved, "
                     f"{pairs.unmatched} outside the ground truth received here)")
        return lines, False
    body = getattr(scene, name)
    summary, ok = summarise(name, np.array(pairs.expected), np.array(pairs.measured),
                            _predicted_rms(body, pairs.expected[-1], scene.tracker),
                            mean_sd_factor(streams.statuses[-1] if streams.statuses else None))
    latency_ms = np.array(pairs.latency) * 1e3
    summary.append(f"  latency        stamp to arrival here: median {np.median(latency_ms):.3f} ms, "
                   f"p99 {np.percentile(latency_ms, 99):.3f} ms"
                   + (f"; {pairs.skipped} frames skipped while the robot moved" if pairs.skipped else "")
                   + (f"; {pairs.unmatched} frames outside the ground truth received here" if pairs.unmatched else ""))
    return lines + summary, ok and not bad_frames


@dataclasses.dataclass
class _Pairs:
    """Tracker poses paired with the true ones they were measured from."""

    expected: list[np.ndarray] = dataclasses.field(default_factory=list)
    measured: list[np.ndarray] = dataclasses.field(default_factory=list)
    latency: list[float] = dataclasses.field(default_factory=list)
    skipped: int = 0
    unmatched: int = 0


def _pair_with_truth(name: str, scene, streams: _Streams, frames: int) -> _Pairs:
    """Pair each pose with the newest true flange pose stamped at or before it; frames while
    the robot moves are skipped (the truth sample may be one period off)."""
    stamps = np.array(streams.truth_stamps)
    poses = np.array(streams.truth_poses)
    pairs = _Pairs()
    for stamp, arrival, _, loc_T_measured in streams.received[name][:frames]:
        pairs.latency.append(arrival - stamp)
        if name in ROBOT_FREE:
            pointer = streams.hand.patient_T_pointer(stamp) if name == contract.POINTER else np.eye(4)
            if pointer is None:  # the hand's parameters changed since they were read
                pairs.unmatched += 1
                continue
            pairs.expected.append(scene.loc_T_patient @ pointer)
            pairs.measured.append(loc_T_measured)
            continue
        i = bisect.bisect_right(stamps, stamp) - 1
        if i < 1 or i + 1 >= len(stamps):
            pairs.unmatched += 1  # outside the ground truth received here (e.g. before discovery)
            continue
        if np.max(np.abs(poses[i + 1][:3, 3] - poses[i - 1][:3, 3])) > 1e-6:
            pairs.skipped += 1
            continue
        pairs.expected.append(scene.loc_T_drf if name == "base_drf" else scene.loc_T_tool(poses[i]))
        pairs.measured.append(loc_T_measured)
    return pairs


def seeg_poses(ready_base_T_tcp: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """Random flange poses of the SEEG target region: x 0.45..0.65, y -0.15..0.15,
    z 0.35..0.50 m, tool axis tilted up to 20 deg from vertical (and turned up to 10 deg)."""
    from targeting_core import se3

    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(count):
        position = rng.uniform([0.45, -0.15, 0.35], [0.65, 0.15, 0.50])
        tilt = se3.axis_angle_rotation(np.r_[rng.normal(size=2), 0.0], np.radians(rng.uniform(0.0, 20.0)))
        spin = se3.axis_angle_rotation([0.0, 0.0, 1.0], np.radians(rng.uniform(-10.0, 10.0)))
        poses.append(se3.make_pose(tilt @ ready_base_T_tcp[:3, :3] @ spin, position))
    return np.array(poses)


def _tour(client, scene, count, lock, received, statuses) -> bool:
    """Move through ``count`` SEEG-like poses and back to the ready pose; True if the tool
    was fitted with every marker at each stop."""
    from targeting_core import se3
    from targeting_core.ros_client import GraphError
    from targeting_core.ros_conversions import matrix_to_pose_stamped
    from targeting_interfaces.action import MoveToPose

    if not client.action(MoveToPose, contract.MOVE_TO_POSE).wait_for_server(timeout_sec=10.0):
        print(f"tour: {contract.MOVE_TO_POSE} not available (is lwr_sim running?)", file=sys.stderr)
        return False

    ok_everywhere = True
    targets = list(seeg_poses(scene.ready_base_T_tcp, count)) + [scene.ready_base_T_tcp]
    print(f"tour: {count} SEEG-like poses, then back to ready")
    for index, target in enumerate(targets):
        goal = MoveToPose.Goal(target=matrix_to_pose_stamped(target, contract.LWR_BASE), duration_scale=0.1)
        try:
            result = client.send_goal(MoveToPose, contract.MOVE_TO_POSE, goal, 70.0).result
        except GraphError as exc:  # rejected, or no result in time
            print(f"  pose {index}: {exc}")
            ok_everywhere = False
            continue
        if result.status != MoveToPose.Result.REACHED:
            print(f"  pose {index}: robot did not reach it ({result.status}: {result.message})")
            continue
        time.sleep(0.4)  # settle; the tracker keeps measuring
        with lock:
            last_status = statuses[-1].tool if statuses else None
            recent = [r for r in received["tool"][-20:]]
        if last_status is None:
            ok_everywhere = False
            continue
        tilt_deg = float(np.degrees(np.arccos(np.clip(-target[2, 2], -1.0, 1.0))))
        line = (f"  pose {index}: flange {np.round(target[:3, 3] * 1e3, 1).tolist()} mm, tilt {tilt_deg:4.1f} deg: "
                f"tool status {last_status.status}, markers {last_status.markers_seen}/{last_status.markers_total}")
        if recent:
            loc_T_tool = scene.loc_T_tool(target)  # nominal target; the true pose differs by ~1 mm
            error_mm, error_deg = se3.distance_mm_deg(loc_T_tool, np.array([r[3] for r in recent]))
            line += f", |measured - nominal target| {error_mm.mean():.2f} mm / {error_deg.mean():.2f} deg"
        view = scene.loc_T_tool(target)
        sight = -view[:3, 3] / np.linalg.norm(view[:3, 3])
        off_sight_deg = np.degrees(np.arccos(np.clip(view[:3, 2] @ sight, -1, 1)))
        line += f", DRF normal {off_sight_deg:.1f} deg off the line of sight"
        print(line + ("" if last_status.status == 0 else f" ({last_status.message})"))
        ok_everywhere = ok_everywhere and last_status.status == 0
    return ok_everywhere


if __name__ == "__main__":
    sys.exit(main())
