"""``scripts/target``: send one IterativeTargeting goal and follow it live.

Prints one line per iteration (each error with its upper confidence bound, the frames
measured, clamp) and the result; exits 0 only when the goal CONVERGED (1 for any other
terminal status, including a goal the node refused as INVALID_GOAL; 2 for bad arguments or
no server).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from targeting_core import contract, se3
from targeting_core.ros_client import GraphClient, GraphError
from targeting_core.ros_conversions import matrix_to_pose_stamped
from targeting_interfaces.action import IterativeTargeting


def parse_target(args: argparse.Namespace) -> np.ndarray:
    """``loc_T_target`` (metres) from the command line's mm / degree / quaternion options."""
    xyz = np.array([args.x_mm, args.y_mm, args.z_mm], dtype=float) * 1e-3
    if args.quat is not None:
        se3.validate_quaternion(args.quat, tol=1e-3, name="--quat")
        rotation = se3.matrix_from_quat(args.quat)
    else:
        axis = np.asarray(args.axis, dtype=float)
        rotation = se3.axis_angle_rotation(axis, math.radians(args.angle_deg)) if args.angle_deg else np.eye(3)
    return se3.make_pose(rotation, xyz)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scripts/target",
        description=f"Send one targeting goal (a tool pose in the {contract.LOCALIZER} frame) to "
                    f"{contract.ITERATIVE_TARGETING} and print one line per iteration. "
                    "Exit code 0 only when the goal CONVERGED.")
    # One positional per coordinate: argparse cannot format a tuple metavar of a positional.
    for axis in "xyz":
        parser.add_argument(f"{axis}_mm", type=float, metavar=axis.upper(),
                            help=f"target tool {axis} in the {contract.LOCALIZER} frame [mm]")
    rot = parser.add_mutually_exclusive_group()
    rot.add_argument("--quat", nargs=4, type=float, metavar=("QX", "QY", "QZ", "QW"),
                     help=f"target orientation as a unit quaternion (x y z w) in the {contract.LOCALIZER} frame")
    rot.add_argument("--angle-deg", type=float, default=0.0,
                     help="target orientation: rotation by this angle [deg] about --axis (default 0 = identity)")
    parser.add_argument("--axis", nargs=3, type=float, default=(0.0, 0.0, 1.0), metavar=("AX", "AY", "AZ"),
                        help="rotation axis for --angle-deg (default 0 0 1)")
    parser.add_argument("--tol-mm", type=float, default=0.0,
                        help=f"translation tolerance [mm] (default {contract.TOLERANCE_MM})")
    parser.add_argument("--tol-deg", type=float, default=0.0,
                        help=f"rotation tolerance [deg] (default {contract.TOLERANCE_DEG})")
    parser.add_argument("--max-iterations", type=int, default=0,
                        help=f"corrective moves allowed (default {contract.MAX_ITERATIONS})")
    parser.add_argument("--gain", type=float, default=0.0, help=f"gain k in (0, 1] (default {contract.GAIN})")
    parser.add_argument("--settle-samples", type=int, default=0,
                        help="fewest tracker frames in a measurement (default: the node's parameter)")
    parser.add_argument("--max-samples", type=int, default=0,
                        help="most tracker frames in a measurement (default: the node's parameter)")
    parser.add_argument("--confidence", type=float, default=0.0,
                        help="probability with which CONVERGED holds, in (0.5, 0.9999] "
                             f"(default {contract.CONFIDENCE})")
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after this many seconds (default 600)")
    parser.add_argument("--server-timeout", type=float, default=10.0,
                        help="wait this long for the action server (default 10 s)")
    return parser


def send_goal(client: GraphClient, loc_T_target: np.ndarray, *, tol_mm=0.0, tol_deg=0.0,
              max_iterations=0, gain=0.0, settle_samples=0, max_samples=0, confidence=0.0,
              timeout=600.0, server_timeout=10.0, on_feedback=None, law=contract.Law.DEFAULT):
    """Send one goal through ``client`` and block until its result; returns ``(status, result)``
    with the targeting status code. A field of 0 means the node's default.

    Raises GraphError when no server answers, the goal is rejected or no result comes
    within ``timeout`` s (the goal is then canceled).
    """
    goal = IterativeTargeting.Goal(
        target=matrix_to_pose_stamped(loc_T_target, contract.LOCALIZER, client.now()),
        translation_tolerance_mm=float(tol_mm), rotation_tolerance_deg=float(tol_deg),
        max_iterations=int(max_iterations), gain=float(gain), settle_samples=int(settle_samples),
        max_samples=int(max_samples), confidence=float(confidence), law=int(law))
    outcome = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout,
                               server_timeout=server_timeout, on_feedback=on_feedback)
    return outcome.result.status, outcome.result


def feedback_line(fb) -> str:
    """One iteration: each error with its upper confidence bound, and the frames measured."""
    clamp = "  (correction clamped)" if fb.clamped else ""
    return (f"iteration {fb.iteration:3d}: {fb.translation_error_mm:9.3f} mm (<= {fb.translation_error_bound_mm:.3f}) "
            f"{fb.rotation_error_deg:8.4f} deg (<= {fb.rotation_error_bound_deg:.4f}) {fb.samples:4d} frames{clamp}")


def result_lines(status: int, result) -> list[str]:
    """The status and message; with the final errors, their bounds, the confidence and the
    frames when the goal measured anything (a refused goal did not)."""
    lines = [f"{contract.status_name(status)}: {result.message}"]
    if result.samples:
        lines += [f"  {result.iterations} corrective moves, final error {result.translation_error_mm:.3f} mm "
                  f"(<= {result.translation_error_bound_mm:.3f}), {result.rotation_error_deg:.4f} deg "
                  f"(<= {result.rotation_error_bound_deg:.4f}) at {result.confidence:.2%} confidence",
                  f"  {result.frames} tracker frames, {result.samples} in the final measurement"]
    return lines


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        loc_T_target = parse_target(args)
    except se3.PoseError as exc:
        print(f"target: {exc}", file=sys.stderr)
        return 2

    def on_feedback(fb):
        print(feedback_line(fb), flush=True)

    try:
        with GraphClient("target_client") as client:
            status, result = send_goal(
                client, loc_T_target, tol_mm=args.tol_mm, tol_deg=args.tol_deg,
                max_iterations=args.max_iterations, gain=args.gain, settle_samples=args.settle_samples,
                max_samples=args.max_samples, confidence=args.confidence, timeout=args.timeout,
                server_timeout=args.server_timeout, on_feedback=on_feedback)
    except GraphError as exc:
        print(f"target: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"target: {exc or 'interrupted'}", file=sys.stderr)
        return 130
    print("\n".join(result_lines(status, result)))
    return 0 if status == contract.Status.CONVERGED else 1


if __name__ == "__main__":
    sys.exit(main())
