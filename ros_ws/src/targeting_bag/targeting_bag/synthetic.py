"""Synthetic recorded targeting runs with a known truth, for tests and benchmarks (ROS-free).

:func:`simulate_run` plays the paper's loop against a scene: the tracker sees the true tool
pose with a small known perturbation, the robot reaches what it is commanded but its true
flange pose differs from the reported one by a fixed error, and ``X_hat = X @ N``; a goal
stops when the upper bounds of both errors (the error plus a fixed margin) are within
tolerance. It returns the messages the graph would publish, with their times;
:func:`write_bag` records them the way ``/recorder`` does (same topics, QoS, writer), and
:func:`message` builds any message of the typestore with defaults for the fields not given.
:func:`legacy_typestore` has the message definitions of before the confidence bounds, to
build bags as older recordings are.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from targeting_bag import bagfile, topics
from targeting_core import contract, se3

BOUND_MARGIN_MM = 0.05
BOUND_MARGIN_DEG = 0.006
"""Upper (lower) confidence bound = error plus (minus) this: about three standard deviations
of the synthetic tracker's error."""
CONFIDENCE = 0.95

BOUND_FIELDS = {
    "targeting_interfaces/msg/TargetingIteration": (
        "samples", "translation_error_bound_mm", "rotation_error_bound_deg", "translation_error_lower_mm",
        "rotation_error_lower_deg", "confidence"),
    "targeting_interfaces/msg/TargetingResult": (
        "translation_error_bound_mm", "rotation_error_bound_deg", "confidence", "samples", "frames"),
}
"""The fields the messages gained with confidence bounds; a bag recorded before lacks them."""


def message(typestore, msgtype: str, **fields):
    """A rosbags message of ``msgtype``: ``fields`` as given, every other field zero/empty."""
    from rosbags.typesys.store import Nodetype

    values = {}
    _, fielddefs = typestore.fielddefs[msgtype]
    for name, (kind, detail) in fielddefs:
        if name in fields:
            values[name] = fields[name]
        elif kind == Nodetype.BASE:
            base = detail[0]
            values[name] = "" if base in ("string", "wstring") else False if base == "bool" else (
                0.0 if base.startswith("float") else 0)
        elif kind == Nodetype.NAME:
            values[name] = message(typestore, detail)
        elif kind == Nodetype.ARRAY:
            (sub_kind, sub), length = detail
            if sub_kind == Nodetype.BASE and sub[0] not in ("string", "wstring"):
                values[name] = np.zeros(length, dtype=np.float64 if sub[0].startswith("float") else np.int64)
            else:
                values[name] = [message(typestore, sub) if sub_kind == Nodetype.NAME else ""
                                for _ in range(length)]
        else:  # sequence
            (sub_kind, sub), _ = detail
            values[name] = (np.zeros(0, dtype=np.float64)
                            if sub_kind == Nodetype.BASE and sub[0].startswith("float") else [])
    return typestore.types[msgtype](**values)


def _stamp(typestore, t_s: float):
    sec = int(np.floor(t_s))
    return message(typestore, "builtin_interfaces/msg/Time", sec=sec,
                   nanosec=int(round((t_s - sec) * 1e9)) % 1_000_000_000)


def _components(typestore, msgtype: str, names: str, values):
    """A message of float fields named by the letters of ``names`` (a Point, a Quaternion...)."""
    return message(typestore, msgtype, **dict(zip(names, map(float, values), strict=True)))


def pose_msg(typestore, a_T_b: np.ndarray):
    xyz, quat = se3.xyz_quat_from_pose(a_T_b)
    return message(typestore, "geometry_msgs/msg/Pose",
                   position=_components(typestore, "geometry_msgs/msg/Point", "xyz", xyz),
                   orientation=_components(typestore, "geometry_msgs/msg/Quaternion", "xyzw", quat))


def header(typestore, t_s: float, frame_id: str):
    """A std_msgs/Header stamped ``t_s`` in ``frame_id``."""
    return message(typestore, "std_msgs/msg/Header", stamp=_stamp(typestore, t_s), frame_id=frame_id)


def pose_stamped(typestore, a_T_b: np.ndarray, frame_id: str, t_s: float):
    return message(typestore, "geometry_msgs/msg/PoseStamped", header=header(typestore, t_s, frame_id),
                   pose=pose_msg(typestore, a_T_b))


@dataclasses.dataclass
class Truth:
    """The scene's true frames of a synthetic run (metres); the patient's only for plan runs."""

    loc_T_drf: np.ndarray
    drf_T_base: np.ndarray
    tcp_T_tool: np.ndarray
    loc_T_patient: np.ndarray | None = None
    tool_T_tip: np.ndarray | None = None
    patient_T_image: np.ndarray | None = None
    head_center_m: np.ndarray | None = None
    """The phantom head's centre in ``patient_drf``."""

    def loc_T_tool(self, base_T_tcp_true):
        return self.loc_T_drf @ self.drf_T_base @ base_T_tcp_true @ self.tcp_T_tool

    def scene_yaml(self) -> str:
        """A minimal scene file holding only these frames and the head's centre (for ``--scene``)."""
        import yaml

        names = ("loc_T_drf", "drf_T_base", "tcp_T_tool", "loc_T_patient", "tool_T_tip", "patient_T_image")
        data = {"frames": {k: se3.pose_to_dict(getattr(self, k)) for k in names if getattr(self, k) is not None}}
        if self.head_center_m is not None:
            data["phantom"] = {"center_mm": [float(v) * 1e3 for v in self.head_center_m], "radius_mm": 90.0}
        return yaml.safe_dump(data)


def default_truth() -> Truth:
    """A generic cell: X and Y far from the identity, the tracker 2 m away."""
    return Truth(
        loc_T_drf=se3.make_pose(se3.axis_angle_rotation([0.2, 1.0, 0.1], np.radians(170.0)), [-0.07, 0.12, 2.49]),
        drf_T_base=se3.make_pose(se3.axis_angle_rotation([0.5, -0.6, 0.6], np.radians(86.0)), [-0.14, 0.05, -0.14]),
        tcp_T_tool=se3.make_pose(se3.axis_angle_rotation([-0.8, -0.8, 0.45], np.radians(124.0)), [-0.085, 0.03, 0.045]))


@dataclasses.dataclass
class GoalSpec:
    """One goal of a synthetic run."""

    injected_deg: float
    start_offset_mm: tuple[float, float, float] = (4.0, -3.0, 2.0)
    start_tilt_deg: float = 1.5
    max_iterations: int = 30
    samples: int = 20
    """Tracker frames per measurement."""
    tracker_bias_deg: float = 0.0
    """A constant rotation of the tool pose the tracker reports (a wrong tool model): the loop
    converges on what it sees, so the true rotation error ends about this far out."""


@dataclasses.dataclass
class GoalTruth:
    """What a synthetic goal really did (to compare the analysis with)."""

    goal_id: str
    status: str
    iterations: int
    tracker_mm: list[float]
    tracker_deg: list[float]
    true_mm: list[float]
    true_deg: list[float]
    bound_mm: list[float]
    bound_deg: list[float]
    frames: int = 0


def simulate_run(goals: list[GoalSpec], truth: Truth | None = None, seed: int = 7,
                 tracker_rate_hz: float = 0.0, tol_mm: float = 0.8, tol_deg: float = 0.05,
                 typestore=None, transforms: bool = False
                 ) -> tuple[list[tuple[str, float, object]], list[GoalTruth], Truth]:
    """Messages ``(topic, time_s, msg)`` of a run of ``goals`` and what really happened.

    With ``tracker_rate_hz`` > 0 the tracker's pose topics are also filled at that rate (for
    throughput benchmarks); otherwise only what the analysis needs is produced. With
    ``transforms`` the run also has the transform tree: Ŷ and X̂ on /tf_static, and per
    measurement the DRFs, the tool, the reported flange (one edge ``lwr_base → lwr_tcp``: the
    synthetic robot has no links) and the goal's target on /tf."""
    ts = typestore or bagfile.make_typestore()
    truth = truth or default_truth()
    rng = np.random.default_rng(seed)
    base_T_tcp_ready = se3.make_pose(se3.axis_angle_rotation([1.0, 0.0, 0.0], np.pi), [0.55, 0.0, 0.45])
    # The robot's absolute error: its true flange pose differs from the reported one.
    reported_T_true = se3.make_pose(se3.axis_angle_rotation([0.3, 0.2, 1.0], np.radians(0.08)),
                                    [0.0008, -0.0005, 0.0004])
    out: list[tuple[str, float, object]] = []
    t = 0.5
    calibration = message(
        ts, "targeting_interfaces/msg/HandEyeCalibration",
        header=message(ts, "std_msgs/msg/Header", stamp=_stamp(ts, t), frame_id=contract.BASE_DRF),
        tcp_t_tool=pose_msg(ts, truth.tcp_T_tool), drf_t_base=pose_msg(ts, truth.drf_T_base),
        method="refined", sample_count=20, translation_rms_mm=0.1, rotation_rms_deg=0.01)
    out.append((contract.CALIBRATION_HAND_EYE, t, calibration))
    if transforms:
        out.append((contract.TF_STATIC, t, tf_message(ts, t, [
            (contract.BASE_DRF, contract.LWR_BASE, truth.drf_T_base),
            (contract.LWR_TCP, contract.TOOL_MODEL, truth.tcp_T_tool)])))
    records: list[GoalTruth] = []

    def ground_truth(time_s: float, base_T_tcp_true: np.ndarray) -> None:
        out.append((contract.LWR_GROUND_TRUTH_TCP_POSE, time_s,
                    pose_stamped(ts, base_T_tcp_true, contract.LWR_BASE, time_s)))

    for k, spec in enumerate(goals):
        goal_id = f"{k:02d}" + rng.bytes(15).hex()
        loc_T_target = truth.loc_T_tool(base_T_tcp_ready @ reported_T_true)
        N = se3.make_pose(se3.axis_angle_rotation([1.0, 1.0, 1.0], np.radians(spec.injected_deg)))
        tcp_T_tool_hat = truth.tcp_T_tool @ N
        base_T_tcp = base_T_tcp_ready @ se3.make_pose(
            se3.axis_angle_rotation(rng.normal(size=3), np.radians(spec.start_tilt_deg)),
            np.asarray(spec.start_offset_mm) * 1e-3)
        record = GoalTruth(goal_id, contract.Status.MAX_ITERATIONS.name, 0, [], [], [], [], [], [])
        bias = se3.make_pose(se3.axis_angle_rotation([0.0, 1.0, 0.0], np.radians(spec.tracker_bias_deg)))
        t_goal = t
        for j in range(spec.max_iterations + 1):
            base_T_tcp_true = base_T_tcp @ reported_T_true
            ground_truth(t + 0.05, base_T_tcp_true)
            loc_T_tool_true = truth.loc_T_tool(base_T_tcp_true)
            tracker_noise = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), np.radians(0.002)),
                                          rng.normal(scale=0.02e-3, size=3))
            loc_T_tool = loc_T_tool_true @ tracker_noise @ bias
            if transforms:
                out.append((contract.TF, t + 0.05, tf_message(ts, t + 0.05, [
                    (contract.LOCALIZER, contract.BASE_DRF, truth.loc_T_drf),
                    (contract.LOCALIZER, contract.TOOL, loc_T_tool),
                    (contract.LWR_BASE, contract.LWR_TCP, base_T_tcp),
                    (contract.LOCALIZER, contract.TARGET, loc_T_target)])))
            if tracker_rate_hz > 0:
                for i in range(int(tracker_rate_hz * 0.2)):
                    ti = t + 0.05 + i / tracker_rate_hz
                    out.append((contract.TRACKER_TOOL_POSE, ti,
                                pose_stamped(ts, loc_T_tool, contract.LOCALIZER, ti)))
                    out.append((contract.TRACKER_BASE_DRF_POSE, ti,
                                pose_stamped(ts, truth.loc_T_drf, contract.LOCALIZER, ti)))
            tool_T_target = se3.inverse(loc_T_tool) @ loc_T_target
            mm, deg = se3.distance_mm_deg(tool_T_target)
            true_mm, true_deg = se3.distance_mm_deg(loc_T_tool_true, loc_T_target)
            record.tracker_mm.append(float(mm))
            record.tracker_deg.append(float(deg))
            record.true_mm.append(float(true_mm))
            record.true_deg.append(float(true_deg))
            record.bound_mm.append(float(mm) + BOUND_MARGIN_MM)
            record.bound_deg.append(float(deg) + BOUND_MARGIN_DEG)
            record.frames += spec.samples
            done = record.bound_mm[-1] < tol_mm and record.bound_deg[-1] < tol_deg
            base_T_tcp_next = base_T_tcp if done else se3.normalize_pose(
                base_T_tcp @ tcp_T_tool_hat @ tool_T_target @ se3.inverse(tcp_T_tool_hat))
            t_it = t + 0.3
            it = message(
                ts, "targeting_interfaces/msg/TargetingIteration",
                header=message(ts, "std_msgs/msg/Header", stamp=_stamp(ts, t_it), frame_id=contract.LOCALIZER),
                goal_id=goal_id, iteration=j, translation_error_mm=record.tracker_mm[-1],
                rotation_error_deg=record.tracker_deg[-1],
                target=pose_stamped(ts, loc_T_target, contract.LOCALIZER, t_it),
                measured_tool_pose=pose_stamped(ts, loc_T_tool, contract.LOCALIZER, t_it),
                reported_tcp_pose=pose_stamped(ts, base_T_tcp, contract.LWR_BASE, t_it),
                commanded_tcp_pose=pose_stamped(ts, base_T_tcp_next, contract.LWR_BASE, t_it),
                injected_calibration_error_deg=float(spec.injected_deg), gain=1.0,
                tool_samples_spread_mm=0.02, samples=spec.samples,
                translation_error_bound_mm=record.bound_mm[-1], rotation_error_bound_deg=record.bound_deg[-1],
                translation_error_lower_mm=max(float(mm) - BOUND_MARGIN_MM, 0.0),
                rotation_error_lower_deg=max(float(deg) - BOUND_MARGIN_DEG, 0.0), confidence=CONFIDENCE)
            out.append((contract.TARGETING_ITERATION, t_it, it))
            record.iterations = j
            if done:
                record.status = contract.Status.CONVERGED.name
                break
            base_T_tcp = base_T_tcp_next
            t += 1.0
        t_end = t + 0.4
        result = message(
            ts, "targeting_interfaces/msg/TargetingResult",
            header=message(ts, "std_msgs/msg/Header", stamp=_stamp(ts, t_end), frame_id=contract.LOCALIZER),
            goal_id=goal_id, status=int(contract.Status[record.status]), status_name=record.status,
            message=f"synthetic {record.status.lower()}", iterations=record.iterations,
            translation_error_mm=record.tracker_mm[-1], rotation_error_deg=record.tracker_deg[-1],
            translation_tolerance_mm=tol_mm, rotation_tolerance_deg=tol_deg, gain=1.0,
            injected_calibration_error_deg=float(spec.injected_deg),
            injected_calibration_error_axis=np.array([1.0, 1.0, 1.0]),
            target=pose_stamped(ts, loc_T_target, contract.LOCALIZER, t_end), duration=t_end - t_goal,
            translation_error_bound_mm=record.bound_mm[-1], rotation_error_bound_deg=record.bound_deg[-1],
            confidence=CONFIDENCE, samples=spec.samples, frames=record.frames)
        out.append((contract.TARGETING_RESULT, t_end, result))
        records.append(record)
        t += 2.0
    out.sort(key=lambda item: item[1])
    return out, records, truth


def tf_message(typestore, t_s: float, edges: list[tuple[str, str, np.ndarray]]):
    """A tf2_msgs/TFMessage of ``(parent, child, parent_T_child)`` edges stamped ``t_s``."""
    transforms = []
    for parent, child, pose in edges:
        xyz, quat = se3.xyz_quat_from_pose(pose)
        transforms.append(message(
            typestore, "geometry_msgs/msg/TransformStamped",
            header=message(typestore, "std_msgs/msg/Header", stamp=_stamp(typestore, t_s), frame_id=parent),
            child_frame_id=child, transform=message(
                typestore, "geometry_msgs/msg/Transform",
                translation=_components(typestore, "geometry_msgs/msg/Vector3", "xyz", xyz),
                rotation=_components(typestore, "geometry_msgs/msg/Quaternion", "xyzw", quat))))
    return message(typestore, contract.TF_MESSAGE, transforms=transforms)


def legacy_typestore():
    """A typestore whose targeting messages lack :data:`BOUND_FIELDS`, as before the
    confidence bounds: messages built with it (fields it lacks are dropped) and bags written
    with it are as older recordings are."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    types: dict = {}
    for package, msg_dir in bagfile.interface_msg_dirs().items():
        for path in sorted(msg_dir.glob("*.msg")):
            msgtype = f"{package}/msg/{path.stem}"
            dropped = BOUND_FIELDS.get(msgtype, ())
            lines = [line for line in path.read_text().splitlines()
                     if len(line.split("#")[0].split()) < 2 or line.split()[1] not in dropped]
            types.update(get_types_from_msg("\n".join(lines), msgtype))
    typestore.register(types)
    return typestore


def write_bag(path: pathlib.Path, messages: list[tuple[str, float, object]], typestore=None,
              custom_data: dict[str, str] | None = None, close: bool = True,
              t0_ns: int = 1_700_000_000_000_000_000) -> bagfile.CrashSafeWriter:
    """Record ``messages`` into a new bag at ``path`` like /recorder (every default topic, its
    QoS). With ``close=False`` the bag is only flushed, as a killed recorder leaves it."""
    ts = typestore or bagfile.make_typestore()
    writer = bagfile.CrashSafeWriter(path)
    for key, value in (custom_data or {}).items():
        writer.set_custom_data(key, value)
    writer.open()
    conns = {spec.name: writer.add_connection(spec.name, spec.msgtype, typestore=ts,
                                              offered_qos_profiles=[topics.rosbags_qos(spec.qos)])
             for spec in contract.TOPICS}
    for topic, t_s, msg in messages:
        writer.write(conns[topic], t0_ns + int(round(t_s * 1e9)), ts.serialize_cdr(msg, conns[topic].msgtype))
    if close:
        writer.close()
    else:
        writer.flush()
    return writer
