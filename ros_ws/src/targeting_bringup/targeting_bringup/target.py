"""``scripts/target``: send one IterativeTargeting goal and follow it live.

The target is a tool pose in the localizer frame, or with ``--relative`` an offset from the
tool's pose as the tracker measures it now, expressed in the tool's own frame (X Y Z along the
tool's axes, ``--angle-deg`` about ``--axis`` of the tool): ``scripts/target --relative 0 0 5``
moves the tool 5 mm along its own z. Prints one line per iteration (each error with its upper
confidence bound, the frames measured, clamp) and the result; exits 0 only when the goal CONVERGED (1 for any other
terminal status, including a goal the node refused as INVALID_GOAL; 2 for bad arguments or
no server).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
from geometry_msgs.msg import PoseStamped

from targeting_core import contract, se3
from targeting_core.ros_client import GraphClient, GraphError
from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
from targeting_interfaces.action import IterativeTargeting


def parse_target(args: argparse.Namespace) -> np.ndarray:
    """The pose the command line gives (metres) from its mm / degree / quaternion options:
    ``loc_T_target``, or with ``--relative`` ``tool_T_target`` (:func:`relative_target`)."""
    xyz = np.array([args.x_mm, args.y_mm, args.z_mm], dtype=float) * 1e-3
    if args.quat is not None:
        se3.validate_quaternion(args.quat, tol=1e-3, name="--quat")
        rotation = se3.matrix_from_quat(args.quat)
    else:
        axis = np.asarray(args.axis, dtype=float)
        rotation = se3.axis_angle_rotation(axis, math.radians(args.angle_deg)) if args.angle_deg else np.eye(3)
    return se3.make_pose(rotation, xyz)


def relative_target(loc_T_tool: np.ndarray, tool_T_target: np.ndarray) -> np.ndarray:
    """``loc_T_target`` of an offset given in the tool's own frame from its measured pose."""
    return se3.validate_pose(loc_T_tool, "tool pose") @ tool_T_target


def current_tool_pose(client: GraphClient, timeout: float) -> np.ndarray:
    """``loc_T_tool`` as the tracker measures it now (GraphError when it does not see the tool)."""
    msg = client.latest(PoseStamped, contract.TRACKER_TOOL_POSE, timeout=timeout)
    return pose_stamped_to_matrix(msg, name=contract.TRACKER_TOOL_POSE)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scripts/target",
        description=f"Send one targeting goal (a tool pose in the {contract.LOCALIZER} frame) to "
                    f"{contract.ITERATIVE_TARGETING} and print one line per iteration. "
                    "Exit code 0 only when the goal CONVERGED.")
    # One positional per coordinate: argparse cannot format a tuple metavar of a positional.
    for axis in "xyz":
        parser.add_argument(f"{axis}_mm", type=float, metavar=axis.upper(),
                            help=f"target tool {axis} in the {contract.LOCALIZER} frame [mm] (with --relative: "
                                 f"the offset along the tool's own {axis} axis)")
    rot = parser.add_mutually_exclusive_group()
    rot.add_argument("--quat", nargs=4, type=float, metavar=("QX", "QY", "QZ", "QW"),
                     help=f"target orientation as a unit quaternion (x y z w) in the {contract.LOCALIZER} frame")
    rot.add_argument("--angle-deg", type=float, default=0.0,
                     help="target orientation: rotation by this angle [deg] about --axis (default 0): absolute, "
                          f"the tool's orientation in the {contract.LOCALIZER} frame (0 = the frame's own), "
                          "unless --relative (then a turn of the tool from where it is)")
    parser.add_argument("--axis", nargs=3, type=float, default=(0.0, 0.0, 1.0), metavar=("AX", "AY", "AZ"),
                        help="rotation axis for --angle-deg (default 0 0 1)")
    parser.add_argument("--relative", action="store_true",
                        help="X Y Z, --angle-deg/--axis and --quat are an offset from the tool's current pose as "
                             f"the tracker measures it ({contract.TRACKER_TOOL_POSE}), in the tool's own frame: "
                             "'--relative 0 0 5' moves the tool 5 mm along its z, '--relative 0 0 0 --angle-deg 2' "
                             "turns it 2 deg about its z")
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
            if args.relative:
                loc_T_target = relative_target(current_tool_pose(client, args.server_timeout), loc_T_target)
                xyz_mm = loc_T_target[:3, 3] * 1e3
                print(f"target: {xyz_mm[0]:.3f} {xyz_mm[1]:.3f} {xyz_mm[2]:.3f} mm in {contract.LOCALIZER} "
                      "(relative to the tool's measured pose)", flush=True)
            status, result = send_goal(
                client, loc_T_target, tol_mm=args.tol_mm, tol_deg=args.tol_deg,
                max_iterations=args.max_iterations, gain=args.gain, settle_samples=args.settle_samples,
                max_samples=args.max_samples, confidence=args.confidence, timeout=args.timeout,
                server_timeout=args.server_timeout, on_feedback=on_feedback)
    except (GraphError, se3.PoseError) as exc:
        print(f"target: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"target: {exc or 'interrupted'}", file=sys.stderr)
        return 130
    print("\n".join(result_lines(status, result)))
    return 0 if status == contract.Status.CONVERGED else 1


if __name__ == "__main__":
    sys.exit(main())
