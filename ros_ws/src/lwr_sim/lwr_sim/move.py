"""Move the simulated LWR 4+ from the command line (a MoveToPose client).

  scripts/ros python -m lwr_sim.move --xyz-mm 550 0 450 --rpy-deg 180 0 180
  scripts/ros python -m lwr_sim.move --ready
  scripts/ros python -m lwr_sim.move --xyz-mm 0 30 0 --relative     # 30 mm along +y

Positions are the flange in ``lwr_base`` [mm]; ``--rpy-deg`` is roll, pitch, yaw about the
fixed x, y, z axes [deg] (R = Rz(yaw) Ry(pitch) Rx(roll)); without it the current flange
orientation is kept. ``180 0 180`` is the ready orientation: flange z straight down.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from targeting_core import contract


def rpy_matrix(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Rotation Rz(yaw) Ry(pitch) Rx(roll) (fixed-axis roll-pitch-yaw, as in URDF)."""
    r, p, y = (math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg))
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def rpy_from_matrix(rotation: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_matrix` [deg]."""
    pitch = math.asin(max(-1.0, min(1.0, -rotation[2, 0])))
    if abs(rotation[2, 0]) < 1.0 - 1e-9:
        roll = math.atan2(rotation[2, 1], rotation[2, 2])
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    else:  # gimbal lock: put everything into yaw
        roll, yaw = 0.0, math.atan2(-rotation[0, 1], rotation[1, 1])
    return tuple(math.degrees(v) for v in (roll, pitch, yaw))


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m lwr_sim.move", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--xyz-mm", type=float, nargs=3, metavar=("X", "Y", "Z"),
                        help="flange position in lwr_base [mm] (with --relative: an offset)")
    parser.add_argument("--rpy-deg", type=float, nargs=3, metavar=("ROLL", "PITCH", "YAW"),
                        help="flange orientation [deg] (with --relative: a rotation in the flange frame)")
    parser.add_argument("--relative", action="store_true",
                        help="offsets from the current pose: position in lwr_base axes, rotation in the flange frame")
    parser.add_argument("--ready", action="store_true", help="go to the ready pose")
    parser.add_argument("--duration-scale", type=float, default=0.0,
                        help="motion time multiplier for this goal (0 = the node's time_scale)")
    parser.add_argument("--timeout", type=float, default=60.0, help="give up after this many seconds")
    args = parser.parse_args(argv)
    if not (args.ready or args.xyz_mm or args.rpy_deg):
        parser.error("give --xyz-mm and/or --rpy-deg, or --ready")
    return args


def target_pose(args: argparse.Namespace, base_T_tcp_now: np.ndarray | None) -> np.ndarray:
    """The goal ``base_T_tcp`` from the arguments and the current pose."""
    from lwr_sim.kinematics import READY_BASE_T_TCP

    if args.ready:
        return READY_BASE_T_TCP.copy()
    if base_T_tcp_now is None:
        raise RuntimeError(f"no {contract.LWR_TCP_POSE} received: is /lwr_sim running?")
    target = base_T_tcp_now.copy()
    if args.relative:
        if args.xyz_mm:
            target[:3, 3] += np.array(args.xyz_mm) * 1e-3
        if args.rpy_deg:
            target[:3, :3] = target[:3, :3] @ rpy_matrix(*args.rpy_deg)
        return target
    if args.xyz_mm:
        target[:3, 3] = np.array(args.xyz_mm) * 1e-3
    if args.rpy_deg:
        target[:3, :3] = rpy_matrix(*args.rpy_deg)
    return target


def main(argv=None) -> int:
    args = parse_args(argv)
    from geometry_msgs.msg import PoseStamped

    from targeting_core.ros_client import GraphClient, GraphError
    from targeting_core.ros_conversions import matrix_to_pose_stamped, pose_stamped_to_matrix
    from targeting_interfaces.action import MoveToPose

    try:
        with GraphClient("lwr_move_cli", num_threads=1) as client:
            if not client.action(MoveToPose, contract.MOVE_TO_POSE).wait_for_server(timeout_sec=10.0):
                raise GraphError(f"{contract.MOVE_TO_POSE} is not available: start the robot with "
                                 "'scripts/run lwr_sim lwr_sim'")
            base_T_tcp_now = None
            if not args.ready:
                try:
                    base_T_tcp_now = pose_stamped_to_matrix(client.latest(PoseStamped, contract.LWR_TCP_POSE, 5.0))
                except GraphError:
                    pass  # target_pose says what is missing
            target = target_pose(args, base_T_tcp_now)
            roll, pitch, yaw = rpy_from_matrix(target[:3, :3])
            print(f"moving the flange to xyz {np.round(target[:3, 3] * 1e3, 2).tolist()} mm, "
                  f"rpy ({roll:.2f}, {pitch:.2f}, {yaw:.2f}) deg in {contract.LWR_BASE}", flush=True)
            goal = MoveToPose.Goal(target=matrix_to_pose_stamped(target, contract.LWR_BASE, client.now()),
                                   duration_scale=args.duration_scale)
            result = client.send_goal(MoveToPose, contract.MOVE_TO_POSE, goal, args.timeout).result
    except RuntimeError as exc:  # GraphError, or target_pose without a current pose
        print(f"lwr_sim.move: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    names = {v: k for k, v in vars(MoveToPose.Result).items() if k.isupper() and isinstance(v, int)}
    print(f"{names.get(result.status, result.status)}: {result.message}")
    if result.final_joint_positions:
        print("joints [deg]:", np.round(np.degrees(result.final_joint_positions), 3).tolist())
        final = pose_stamped_to_matrix(result.final_tcp_pose)
        print("flange [mm]:", np.round(final[:3, 3] * 1e3, 3).tolist(), f"(motion {result.duration:.2f} s)")
    return 0 if result.status == MoveToPose.Result.REACHED else 1


if __name__ == "__main__":
    sys.exit(main())
