"""The request kinds of the robustness battery (test/test_fuzz_graph.py): Hypothesis strategies
of malformed goals, tolerances out of range, bad and oversized calibration files, and the user's
program that the battery interrupts. Builds requests only: no graph, no ROS node."""

from __future__ import annotations

import math
import os
import signal
import subprocess

import numpy as np
import yaml
from geometry_msgs.msg import PointStamped, PoseStamped
from hypothesis import strategies as st

from calibration import solvers, storage
from targeting_core import contract, se3
from targeting_core.plan import ENTRY_INSIDE_TOLERANCE_MM
from targeting_interfaces.action import AlignTrajectory, MoveToPose

huge = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300])
not_positive = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, -1e300]), st.floats(-1e6, -1e-9))
TARGETING_CORRUPTIONS = {
    "position": st.tuples(st.sampled_from("xyz"), huge),
    "orientation": st.tuples(unit := st.floats(-2.0, 2.0), unit, unit, unit).filter(
        lambda q: abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 0.01),
    "frame_id": st.sampled_from(["", "lwr_base", "tool", "Localizer", "map", "localizer/", "x" * 300]),
    "translation_tolerance_mm": not_positive,
    "rotation_tolerance_deg": not_positive,
    "gain": st.one_of(huge, st.floats(1.0001, 1e6), st.floats(-1e6, -1e-9)),
    "confidence": st.one_of(st.floats(1e-9, 0.5), st.floats(0.99991, 1e6), st.just(math.nan)),
    "settle_samples": st.integers(contract.SAMPLES_LIMIT + 1, 2**32 - 1),
    "max_samples": st.integers(contract.SAMPLES_LIMIT + 1, 2**32 - 1),
    "law": st.integers(3, 255),
    "distance_m": st.sampled_from([2.5, 1e3, 1e300]),
    "out_of_reach_m": st.sampled_from([0.9, 1.2]),
}
"""Each makes a goal invalid: a malformed field, or a target nobody can reach (the target moved
that far along the base's x axis: beyond the tool's reach, or absurdly far)."""


def corrupt_target(target: PoseStamped, corruptions: dict) -> dict:
    """Apply the ``position``, ``orientation`` and ``frame_id`` corruptions to a goal's
    ``target``; returns the other corruptions (the goal's own fields)."""
    rest = {}
    for name, value in corruptions.items():
        if name == "position":
            setattr(target.pose.position, value[0], value[1])
        elif name == "orientation":
            o = target.pose.orientation
            o.x, o.y, o.z, o.w = value
        elif name == "frame_id":
            target.header.frame_id = value
        else:
            rest[name] = value
    return rest


@st.composite
def malformed_goals(draw):
    names = draw(st.lists(st.sampled_from(sorted(TARGETING_CORRUPTIONS)), min_size=1, max_size=3, unique=True))
    return {name: draw(TARGETING_CORRUPTIONS[name]) for name in names}


MOVE_CORRUPTIONS = {
    "position": st.tuples(st.sampled_from("xyz"), huge),
    "orientation": TARGETING_CORRUPTIONS["orientation"],
    "frame_id": st.sampled_from(["", "localizer", "lwr_tcp", "LWR_BASE", "x" * 300]),
    "duration_scale": st.one_of(huge, st.sampled_from([1e-300, 5e-324]), st.floats(-1e6, -1e-12),
                                st.floats(1e5, 1e12), st.floats(1e-12, 9e-5)),
    "far": st.sampled_from([(1.5, 0.0, 0.4), (0.05, 0.0, 0.40), (0.0, 0.0, 1.5)]),
}


@st.composite
def malformed_moves(draw):
    names = draw(st.lists(st.sampled_from(sorted(MOVE_CORRUPTIONS)), min_size=1, max_size=3, unique=True))
    return {name: draw(MOVE_CORRUPTIONS[name]) for name in names}


MOVE_STATUS = {getattr(MoveToPose.Result, name): name
               for name in ("REACHED", "UNREACHABLE", "JOINT_LIMITS", "INVALID_GOAL", "CANCELED", "BUSY")}
BAD = st.sampled_from([-1.0, -1e-9, -1e300, math.nan, math.inf, -math.inf])
TOLERANCES_OUT_OF_RANGE = {
    "translation_tolerance_mm": BAD,
    "rotation_tolerance_deg": st.one_of(BAD, st.floats(180.0, 1e300, exclude_min=True)),
    "distance_tolerance_mm": BAD,
    "angle_tolerance_deg": st.one_of(BAD, st.floats(90.0, 1e300)),
    "depth_tolerance_mm": BAD,
    "keep_out_radius_mm": BAD,
    "entry_inside_mm": st.floats(ENTRY_INSIDE_TOLERANCE_MM + 0.5, 70.0)}
"""IterativeTargeting's (the first two) and AlignTrajectory's tolerances out of their ranges, and an
entry that far inside the keep-out sphere (its radius 50 mm)."""


def point(xyz) -> PointStamped:
    msg = PointStamped()
    msg.header.frame_id = contract.PATIENT_DRF
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in xyz)
    return msg


def line_goal(patient_T_tip: np.ndarray, field: str | None = None, value: float = 0.0) -> AlignTrajectory.Goal:
    """A valid line in patient_drf, its tip place 5 mm from the tip at ``patient_T_tip``, with
    ``field`` set to ``value`` (``entry_inside_mm``: the entry that far inside a 50 mm keep-out sphere)."""
    patient_T_tip = patient_T_tip @ se3.translation_pose([0.005, 0.0, 0.0])
    axis, entry = patient_T_tip[:3, 2], patient_T_tip[:3, 3] + 0.01 * patient_T_tip[:3, 2]
    goal = AlignTrajectory.Goal(entry=point(entry), target_point=point(entry + 0.06 * axis), standoff_mm=10.0,
                                distance_tolerance_mm=1.0, angle_tolerance_deg=0.2)
    if field == "entry_inside_mm":
        goal.keep_out_center, goal.keep_out_radius_mm = point(entry + (0.05 - value * 1e-3) * axis).point, 50.0
    elif field is not None:
        setattr(goal, field, value)
    return goal


CLIENT = """
import json, sys
import numpy as np
from targeting_core import contract
from targeting_core.ros_client import GraphClient, GraphError
from targeting_core.ros_conversions import matrix_to_pose_stamped
from targeting_interfaces.action import IterativeTargeting
fields = json.loads(sys.argv[1])
target = matrix_to_pose_stamped(np.array(fields.pop("loc_T_target")), contract.LOCALIZER)
goal = IterativeTargeting.Goal(target=target, **fields)
try:
    with GraphClient("fuzz_client") as client:
        outcome = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout=120.0,
                                   on_accepted=lambda _handle: print("accepted", flush=True))
    print(outcome.result.message)
except KeyboardInterrupt as exc:
    print(f"client: {exc}", file=sys.stderr)
    sys.exit(130)
except GraphError as exc:
    print(f"client: {exc}", file=sys.stderr)
    sys.exit(2)
"""
"""A user's program: one slow goal through GraphClient.send_goal, exiting 130 on Ctrl-C and 2 on a GraphError."""
NOISE = ("Traceback", "never retrieved", "Destroyable")


yaml_leaf = st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=20))
yaml_docs = st.recursive(yaml_leaf, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=12), inner, max_size=4)), max_leaves=20)


@st.composite
def bad_files(draw, good_text: str):
    kind = draw(st.sampled_from(["bytes", "yaml", "truncated", "mutated", "deep"]))
    if kind == "bytes":
        return draw(st.binary(max_size=400))
    if kind == "yaml":
        return yaml.safe_dump(draw(yaml_docs)).encode()
    if kind == "truncated":
        return good_text[:draw(st.integers(0, len(good_text) - 40))].encode()
    if kind == "deep":
        depth = draw(st.integers(33, 5000))
        return ("calibration: " + "[" * depth + "]" * depth + "\n").encode()
    doc = yaml.safe_load(good_text)
    section = draw(st.sampled_from(["calibration", "samples"]))
    if section == "samples" and doc.get("samples"):
        doc["samples"][0][draw(st.sampled_from(sorted(doc["samples"][0])))] = draw(yaml_leaf)
    else:
        doc["calibration"][draw(st.sampled_from(sorted(doc["calibration"])))] = draw(yaml_docs)
    return yaml.safe_dump(doc, sort_keys=False).encode()


@st.composite
def bomb_files(draw, sample: str) -> tuple[str, str]:
    """``(kind, text)``: legal-looking YAML past the node's bounds (``sample``: one saved sample
    as a flow mapping): aliases of one sample, aliases of aliases, more samples than a compute
    takes, over 4 MiB of samples, nesting past the depth bound."""
    kind = draw(st.sampled_from(["aliases", "nested aliases", "samples", "oversized", "deep"]))
    if kind == "aliases":
        aliases = ", ".join(["*s"] * draw(st.integers(solvers.MAX_SAMPLES, 100_000)))
        return kind, f"format_version: 1\nsamples: [&s {sample}, {aliases}]\n"
    if kind == "nested aliases":
        width, depth = draw(st.integers(13, 50)), draw(st.integers(3, 5))
        lines = ["a0: &a0 [" + ", ".join(["0.5"] * 100) + "]"]
        lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * width)}]" for i in range(1, depth + 1)]
        return kind, "format_version: 1\n" + "\n".join(lines) + f"\nsamples:\n- *a{depth}\n"
    if kind == "deep":
        depth, (opening, closing) = draw(st.integers(33, 10**6)), draw(st.sampled_from([("[", "]"), ("{a: ", "}")]))
        return kind, "format_version: 1\nsamples: " + opening * depth + closing * depth + "\n"
    count = (draw(st.integers(solvers.MAX_SAMPLES + 1, 2000)) if kind == "samples"
             else storage.MAX_FILE_BYTES // len(sample) + draw(st.integers(1, 1000)))
    return kind, "format_version: 1\nsamples:\n" + f"- {sample}\n" * count


def finish(proc: subprocess.Popen, timeout: float) -> int | None:
    """The exit code of the user's program within ``timeout``; None (and the program killed) after it."""
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None
