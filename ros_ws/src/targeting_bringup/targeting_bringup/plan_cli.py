"""``scripts/plan PLAN.yaml``: run a surgical plan (DESIGN.md §8) on the running graph.

The plan is validated first: a bad plan is refused before the robot moves (exit 2), naming the
trajectory and the field. Then, for each trajectory in order, the guide retreats along its
axis until its tip is ``--clearance-mm`` outside the head, goes around the head to the
approach point on the next line (that far outside the head, no straight move through it) and
along the line to ``--final-approach-mm`` before the tip's standoff place with MoveToPose, and
an AlignTrajectory goal (``name`` = the trajectory's) puts the guide on the line. One live line
per trajectory, a table at the end; ``--json`` writes per trajectory the
AlignTrajectory result fields plus ``name``, ``time_s`` and — when ground truth is on the graph
(``/lwr/ground_truth/tcp_pose`` and the scene file) — ``true_entry_error_mm``,
``true_target_error_mm``, ``true_angle_error_deg``, and the truth check says whether every
CONVERGED trajectory is truly within tolerance. A trajectory that fails leaves the rest of the
plan running. Exit 0 only when every trajectory CONVERGED (and, with ground truth, truly so);
1 otherwise, 2 for a bad plan or no graph.

The moves between trajectories are open loop, through the calibration on
``/calibration/hand_eye`` and the tracker's current view of the plan's frame; the approach
roll is the one AlignTrajectory would choose (visibility margin combined with the joint
margin from ``/lwr/check_reach``), or with ``--fixed-roll`` the roll the guide has (the goal
then keeps it: the baseline that shows why the roll is chosen).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time
from typing import Any

import numpy as np
from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from sensor_msgs.msg import JointState

from lwr_sim.kinematics import LwrKinematics
from targeting_bag import analysis
from targeting_bringup.graph_runner import move_to, true_base_T_tcp
from targeting_bringup.transit import TransitRouter
from targeting_core import contract, se3
from targeting_core import line as ln
from targeting_core import plan as pl
from targeting_core.alignment import ROLL_CANDIDATES, ROLL_HYSTERESIS_DEG, RollScore, alignment_from_goal
from targeting_core.loop import TargetingAborted
from targeting_core.ros_client import GraphClient, GraphError
from targeting_core.ros_conversions import (
    matrix_to_pose_msg,
    pose_msg_to_matrix,
    pose_stamped_to_matrix,
    stamp_to_seconds,
)
from targeting_interfaces.action import AlignTrajectory
from targeting_interfaces.msg import HandEyeCalibration
from targeting_interfaces.srv import CheckReach
from tracker_sim.scene import load_scene

CLEARANCE_MM = 30.0
"""Default distance of the tip from the head's surface while moving between trajectories."""
FINAL_APPROACH_MM = 10.0
"""Default length of the closed loop's share of the approach: from the clearance point the
guide moves open loop along the line to this far before the tip's standoff place, and
AlignTrajectory makes the rest. Short enough that the law's first correction is a full one
(the adaptive law scales a first move longer than ``PROBE_OF_ENVELOPE`` × ``envelope_mm``,
18 mm by default, see ``targeting_core.targeting_node``), long enough that the first
measurement is far from the target and so takes few frames and gives the law a motion pair."""

RESULT_FIELDS = ("status", "message", "iterations", "entry_error_mm", "target_error_mm", "angle_error_deg",
                 "depth_error_mm", "entry_error_bound_mm", "target_error_bound_mm", "angle_error_bound_deg",
                 "depth_error_bound_mm", "roll_deg", "samples", "confidence", "calibration_correction_deg")
"""The AlignTrajectory result fields a record carries (``status`` as its name)."""

TRUE_FIELDS = ("true_entry_error_mm", "true_target_error_mm", "true_angle_error_deg")



def default_plan_path() -> pathlib.Path:
    """The default SEEG plan, ``targeting_bringup/config/seeg_plan.yaml`` (source tree, else the
    install's share directory)."""
    here = pathlib.Path(__file__).resolve().parents[1] / "config" / "seeg_plan.yaml"
    if here.is_file():
        return here
    return pathlib.Path(get_package_share_directory("targeting_bringup")) / "config" / "seeg_plan.yaml"


def _law(text: str) -> contract.Law:
    try:
        return contract.Law.from_label(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="scripts/plan", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("plan", type=pathlib.Path, nargs="?", default=None,
                        help="plan YAML (default: the default SEEG plan, config/seeg_plan.yaml)")
    parser.add_argument("--json", type=pathlib.Path, default=None, metavar="OUT",
                        help="write the per-trajectory records to this JSON file")
    parser.add_argument("--law", type=_law, metavar="{" + ",".join(law.label for law in contract.Law) + "}",
                        default=contract.Law.DEFAULT,
                        help="correction law (default: the targeting node's default_law)")
    parser.add_argument("--fixed-roll", action="store_true",
                        help="keep the roll the guide arrives with instead of choosing it (baseline)")
    parser.add_argument("--clearance-mm", type=float, default=CLEARANCE_MM,
                        help=f"tip distance from the head while moving between trajectories (default {CLEARANCE_MM:g})")
    parser.add_argument("--final-approach-mm", type=float, default=FINAL_APPROACH_MM,
                        help="the open-loop approach stops this far before the tip's standoff place, "
                             f"AlignTrajectory makes the rest (default {FINAL_APPROACH_MM:g})")
    parser.add_argument("--tool", type=pathlib.Path, default=None,
                        help="tool definition YAML (default: the default tool; must match /targeting's tool_T_tip)")
    parser.add_argument("--scene", type=pathlib.Path, default=None,
                        help="scene file for the true errors (default: the default scene)")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="run only these trajectories (in the plan's order)")
    parser.add_argument("--confidence", type=float, default=0.0, help="confidence of CONVERGED (default 0.95)")
    parser.add_argument("--distance-tolerance-mm", type=float, default=0.0,
                        help=f"entry and target distance tolerance (default {contract.TOLERANCE_MM})")
    parser.add_argument("--angle-tolerance-deg", type=float, default=0.0,
                        help=f"angle tolerance (default {contract.TOLERANCE_DEG})")
    parser.add_argument("--timeout", type=float, default=600.0, help="per trajectory [s] (default 600)")
    return parser


# ------------------------------------------------------------------------ records and table


def record_from_result(name: str, result: Any, time_s: float, truth: ln.LineErrors | None) -> dict:
    """One trajectory's JSON record: the result fields, ``name``, ``time_s`` and the true errors."""
    record: dict[str, Any] = {"name": name}
    for field in RESULT_FIELDS:
        value = getattr(result, field)
        record[field] = contract.status_name(value) if field == "status" else value
    record["time_s"] = round(float(time_s), 3)
    if truth is not None:
        record.update(true_entry_error_mm=truth.entry_mm, true_target_error_mm=truth.target_mm,
                      true_angle_error_deg=truth.angle_deg)
    return record


def failed_record(name: str, status: contract.Status, message: str, time_s: float) -> dict:
    """A trajectory that ended before or without its AlignTrajectory result (e.g. the approach failed)."""
    record = {field: 0 for field in RESULT_FIELDS}
    record.update(name=name, status=status.name, message=message, time_s=round(float(time_s), 3))
    return record


def live_line(record: dict) -> str:
    """One trajectory as it ends (or, with ``iteration``, as it runs)."""
    head = f"{record['name']:>8s} {record.get('status', 'RUNNING'):16s}"
    if record.get("status") not in (None, contract.Status.CONVERGED.name) and not record.get("samples"):
        return f"{head} {record.get('message', '')}"
    iterations = record.get("iterations", record.get("iteration", 0))
    text = (f"{head} it {iterations:3d}  entry {record['entry_error_mm']:6.3f}"
            f"  target {record['target_error_mm']:6.3f} mm  angle {record['angle_error_deg']:7.4f} deg"
            f"  depth {record['depth_error_mm']:+6.2f} mm  roll {record['roll_deg']:6.1f} deg")
    if "time_s" in record:
        text += f"  {record['time_s']:6.1f} s"
    if record.get("true_entry_error_mm") is not None:
        text += (f"  true {record['true_entry_error_mm']:.3f}/{record['true_target_error_mm']:.3f} mm "
                 f"{record['true_angle_error_deg']:.4f} deg")
    return text


TABLE_HEADER = ("trajectory | status           | it | entry mm (bound)  | target mm (bound) | angle deg (bound)  "
                "| depth mm | roll deg | time s | true entry | true target | true angle")


def table(records: list[dict]) -> list[str]:
    """The final table: a header, a rule, a line per trajectory and a summary line."""
    lines = [TABLE_HEADER, "".join("+" if c == "|" else "-" for c in TABLE_HEADER)]
    for r in records:
        true = ("   n/a     |     n/a     |    n/a" if r.get("true_entry_error_mm") is None else
                f"{r['true_entry_error_mm']:10.3f} | {r['true_target_error_mm']:11.3f} | "
                f"{r['true_angle_error_deg']:10.4f}")
        lines.append(f"{r['name']:10s} | {r['status']:16s} | {r['iterations']:2d} | "
                     f"{r['entry_error_mm']:6.3f} ({r['entry_error_bound_mm']:6.3f}) | "
                     f"{r['target_error_mm']:6.3f} ({r['target_error_bound_mm']:6.3f})  | "
                     f"{r['angle_error_deg']:6.4f} ({r['angle_error_bound_deg']:6.4f})  | "
                     f"{r['depth_error_mm']:+8.2f} | {r['roll_deg']:8.1f} | {r['time_s']:6.1f} | {true}")
    converged = sum(r["status"] == contract.Status.CONVERGED.name for r in records)
    times = [r["time_s"] for r in records]
    lines.append(f"{converged}/{len(records)} trajectories CONVERGED"
                 + (f", median {float(np.median(times)):.1f} s per trajectory" if times else ""))
    return lines


def truth_check(records: list[dict], distance_tolerance_mm: float = contract.TOLERANCE_MM,
                angle_tolerance_deg: float = contract.TOLERANCE_DEG) -> analysis.TruthCheck:
    """Every CONVERGED trajectory's true entry, target and angle errors against the default
    tolerances (the goals' own: the CLI sends 0, the defaults)."""
    converged = [r for r in records if r["status"] == contract.Status.CONVERGED.name]
    checked = [r for r in converged if r.get("true_entry_error_mm") is not None]
    outside = [f"{r['name']}: true entry {r['true_entry_error_mm']:.3f} mm, target {r['true_target_error_mm']:.3f} mm, "
               f"angle {r['true_angle_error_deg']:.4f} deg (tolerance {distance_tolerance_mm:g} mm, "
               f"{angle_tolerance_deg:g} deg)"
               for r in checked if not (r["true_entry_error_mm"] < distance_tolerance_mm
                                        and r["true_target_error_mm"] < distance_tolerance_mm
                                        and r["true_angle_error_deg"] < angle_tolerance_deg)]
    return analysis.TruthCheck(len(converged), len(checked), outside, "no ground truth on the graph")


def exit_code(records: list[dict]) -> int:
    """0 only when there were trajectories and every one CONVERGED."""
    return 0 if records and all(r["status"] == contract.Status.CONVERGED.name for r in records) else 1


# ------------------------------------------------------------------------------ on the graph


@dataclasses.dataclass
class PlanRunner:
    """Runs trajectories of one plan on the graph through a GraphClient."""

    client: Any
    plan: pl.Plan
    tool: ln.ToolDefinition
    clearance_m: float
    law: contract.Law = contract.Law.DEFAULT
    fixed_roll: bool = False
    confidence: float = 0.0
    tolerances: tuple[float, float] = (0.0, 0.0)
    """AlignTrajectory's distance [mm] and angle [deg] tolerances (0: the node's defaults)."""
    timeout_s: float = 600.0
    scene: Any = None
    """The scene for the true errors; None: no truth."""
    final_approach_m: float = FINAL_APPROACH_MM * 1e-3

    def __post_init__(self) -> None:
        calibration = self.client.latest(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, timeout=10.0)
        self.tcp_T_tool_hat = pose_msg_to_matrix(calibration.tcp_t_tool)
        self.drf_T_base_hat = pose_msg_to_matrix(calibration.drf_t_base)
        self.tcp_T_tip_hat = self.tcp_T_tool_hat @ self.tool.tool_T_tip
        self.kinematics = LwrKinematics.nominal()  # lwr_sim's model: how it will drive each move

    # -------------------------------------------------------------- where things are

    def _latest_pose(self, topic: str) -> np.ndarray:
        return pose_stamped_to_matrix(self.client.latest(PoseStamped, topic, timeout=5.0), name=topic)

    def loc_T_frame(self) -> np.ndarray:
        if self.plan.frame == contract.LOCALIZER:
            return np.eye(4)
        topic = {contract.BASE_DRF: contract.TRACKER_BASE_DRF_POSE,
                 contract.PATIENT_DRF: contract.TRACKER_PATIENT_DRF_POSE}[self.plan.frame]
        return self._latest_pose(topic)

    def base_T_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """``(base_T_frame, loc_T_frame)`` as the calibration and the tracker see them now."""
        loc_T_base = self._latest_pose(contract.TRACKER_BASE_DRF_POSE) @ self.drf_T_base_hat
        loc_T_frame = self.loc_T_frame()
        return se3.inverse(loc_T_base) @ loc_T_frame, loc_T_frame

    def base_T_tcp(self) -> np.ndarray:
        return self._latest_pose(contract.LWR_TCP_POSE)

    def joints(self) -> np.ndarray:
        """The arm's joint positions now (``/joint_states``), in the model's joint order."""
        state = self.client.latest(JointState, contract.JOINT_STATES, timeout=5.0)
        positions = dict(zip(state.name, state.position, strict=True))
        missing = [n for n in self.kinematics.joint_names if n not in positions]
        if missing:
            raise GraphError(f"{contract.JOINT_STATES} lacks joint(s) {', '.join(missing)}")
        return np.array([positions[n] for n in self.kinematics.joint_names], dtype=float)

    def transit(self, base_T_frame: np.ndarray, frame_T_waypoints: list[np.ndarray]) -> tuple[bool, str]:
        """Move the tip through the waypoints, each move first checked along the joint path the
        arm will take (:class:`~targeting_bringup.transit.TransitRouter`: split where the tip would
        come near the head, PlanError where it cannot be kept out)."""
        router = TransitRouter(self.kinematics, base_T_frame, self.plan.head, self.tcp_T_tip_hat)
        routed = router.route(self.joints(), [base_T_frame @ w for w in frame_T_waypoints])
        for base_T_tip in routed.base_T_tips:
            reached, message = self.move_tip(base_T_tip)
            if not reached:
                return False, message
        return True, ""

    # -------------------------------------------------------------- the approach

    def approach_roll(self, line: ln.Line, frame_T_tip: np.ndarray, base_T_frame: np.ndarray,
                      loc_T_frame: np.ndarray) -> float:
        """The roll to arrive with: kept (``fixed_roll``) or scored as AlignTrajectory scores it."""
        current = ln.roll_of(frame_T_tip, line)
        if self.fixed_roll:
            return current
        candidates = current + ln.roll_candidates(ROLL_CANDIDATES)
        poses = [ln.tip_pose_on_line(line, float(r)) for r in candidates]
        reach = self.check_reach([base_T_frame @ p @ se3.inverse(self.tcp_T_tip_hat) for p in poses])
        tip_T_tool = se3.inverse(self.tool.tool_T_tip)
        values = [RollScore(ln.visibility_margin_deg(loc_T_frame @ pose @ tip_T_tool, self.tool.drf_normal,
                                                     volume=ln.ViewVolume()), margin if ok else None).value()
                  for pose, (ok, margin) in zip(poses, reach, strict=True)]
        feasible = [(value, float(roll)) for roll, value in zip(candidates, values, strict=True) if value is not None]
        if not feasible:
            return current  # no feasible roll: the goal will end with the status that says so
        best_value, best_roll = max(feasible)
        if values[0] is not None and best_value - values[0] < ROLL_HYSTERESIS_DEG:
            return current
        return best_roll

    def check_reach(self, base_T_tcps: list[np.ndarray]) -> list[tuple[bool, float]]:
        request = CheckReach.Request(poses=[matrix_to_pose_msg(p) for p in base_T_tcps])
        response = self.client.call(CheckReach, contract.CHECK_REACH, request, timeout=10.0)
        return [(bool(ok), float(margin)) for ok, margin in zip(response.reachable, response.joint_margin_deg,
                                                                strict=True)]

    def move_tip(self, base_T_tip: np.ndarray) -> tuple[bool, str]:
        return move_to(self.client, base_T_tip @ se3.inverse(self.tcp_T_tip_hat), timeout=self.timeout_s)

    # -------------------------------------------------------------- one trajectory

    def run(self, trajectory: pl.Trajectory, on_feedback=None) -> dict:
        started = time.monotonic()
        line = trajectory.line
        base_T_frame, loc_T_frame = self.base_T_frame()
        frame_T_base = se3.inverse(base_T_frame)
        frame_T_tip = frame_T_base @ self.base_T_tcp() @ self.tcp_T_tip_hat
        roll = self.approach_roll(line, frame_T_tip, base_T_frame, loc_T_frame)
        waypoints = pl.approach_waypoints(frame_T_tip, line, roll, self.plan.head, self.clearance_m,
                                          self.final_approach_m)
        reached, message = self.transit(base_T_frame, waypoints)
        if not reached:
            return failed_record(trajectory.name, contract.Status.ROBOT_FAILED,
                                 f"approach move failed: {message}", time.monotonic() - started)
        result = self.align(trajectory, on_feedback)
        truth = None
        if self.scene is not None:
            base_T_tcp_true = true_base_T_tcp(self.client, stamp_to_seconds(self.client.now()))
            frame_T_tip_true = self.scene.frame_T_loc(self.plan.frame) @ self.scene.loc_T_tip(base_T_tcp_true)
            truth = ln.line_errors(frame_T_tip_true, line)
        return record_from_result(trajectory.name, result, time.monotonic() - started, truth)

    def align(self, trajectory: pl.Trajectory, on_feedback=None):
        def point(xyz: np.ndarray) -> PointStamped:
            msg = PointStamped(point=Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])))
            msg.header.frame_id, msg.header.stamp = self.plan.frame, self.client.now()
            return msg

        goal = AlignTrajectory.Goal(entry=point(trajectory.line.entry), target_point=point(trajectory.line.target),
                                    standoff_mm=trajectory.line.standoff_m * 1e3, law=int(self.law),
                                    confidence=float(self.confidence), name=trajectory.name,
                                    distance_tolerance_mm=float(self.tolerances[0]),
                                    angle_tolerance_deg=float(self.tolerances[1]),
                                    fixed_roll=self.fixed_roll, keep_out_center=point(self.plan.head.center_m).point,
                                    keep_out_radius_mm=float(self.plan.head.radius_m * 1e3))
        return self.client.send_goal(AlignTrajectory, contract.ALIGN_TRAJECTORY, goal, self.timeout_s,
                                     on_feedback=on_feedback).result

    def retreat(self) -> tuple[bool, str]:
        """Back the guide out of the last trajectory (the plan's end)."""
        base_T_frame, _ = self.base_T_frame()
        frame_T_tip = se3.inverse(base_T_frame) @ self.base_T_tcp() @ self.tcp_T_tip_hat
        point = pl.retreat_point(frame_T_tip, self.plan.head, self.clearance_m)
        return self.transit(base_T_frame, [se3.make_pose(frame_T_tip[:3, :3], point)])


def run_plan(client, plan: pl.Plan, tool: ln.ToolDefinition, args: argparse.Namespace, scene=None,
             out=sys.stdout) -> list[dict]:
    """Every selected trajectory of ``plan`` in order; prints one live line per trajectory."""
    runner = PlanRunner(client, plan, tool, args.clearance_mm * 1e-3, args.law, args.fixed_roll,
                        args.confidence, (args.distance_tolerance_mm, args.angle_tolerance_deg), args.timeout, scene,
                        args.final_approach_mm * 1e-3)
    live = out.isatty()
    records = []
    for trajectory in plan.trajectories:
        if args.only and trajectory.name not in args.only:
            continue

        def on_feedback(fb, name=trajectory.name):
            if live:
                print("\r" + live_line({"name": name, "iteration": fb.iteration, "entry_error_mm": fb.entry_error_mm,
                                        "target_error_mm": fb.target_error_mm, "angle_error_deg": fb.angle_error_deg,
                                        "depth_error_mm": fb.depth_error_mm, "roll_deg": fb.roll_deg}),
                      end="", file=out, flush=True)

        try:
            record = runner.run(trajectory, on_feedback)
        except (GraphError, se3.PoseError, pl.PlanError) as exc:  # one trajectory's failure leaves the plan going
            record = failed_record(trajectory.name, contract.Status.ROBOT_FAILED, str(exc), 0.0)
        records.append(record)
        print(("\r" if live else "") + live_line(record), file=out, flush=True)
    try:
        reached, message = runner.retreat()
    except (GraphError, se3.PoseError, pl.PlanError) as exc:
        reached, message = False, str(exc)
    if not reached:
        print(f"plan: the final retreat was not made: {message}", file=sys.stderr, flush=True)
    return records


def check_options(args: argparse.Namespace, plan: pl.Plan) -> None:
    """Every option judged before anything moves, as /targeting will judge the goals they make
    (:func:`targeting_core.alignment.alignment_from_goal` on each trajectory); PlanError naming
    the option."""
    if not (np.isfinite(args.final_approach_mm) and args.final_approach_mm >= 0.0):
        raise pl.PlanError(f"--final-approach-mm must be finite and >= 0, got {args.final_approach_mm}")
    if not (np.isfinite(args.timeout) and args.timeout > 0.0):
        raise pl.PlanError(f"--timeout must be finite and > 0 s, got {args.timeout}")
    try:
        contract.resolve_confidence(args.confidence)
    except ValueError as exc:
        raise pl.PlanError(f"--confidence: {exc}") from None
    for trajectory in plan.trajectories:
        line = trajectory.line
        try:
            alignment_from_goal(plan.frame, line.entry, plan.frame, line.target, line.standoff_m * 1e3,
                                args.distance_tolerance_mm, args.angle_tolerance_deg)
        except TargetingAborted as exc:
            raise pl.PlanError(f"trajectory {trajectory.name!r} with --distance-tolerance-mm "
                               f"{args.distance_tolerance_mm:g} / --angle-tolerance-deg "
                               f"{args.angle_tolerance_deg:g}: {exc.message}") from None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        plan = pl.load_plan(args.plan or default_plan_path())
        tool = ln.load_tool_definition(args.tool)
        pl.safe_sphere_radius(plan.head, args.clearance_mm * 1e-3)
        check_options(args, plan)
    except (pl.PlanError, ln.LineError) as exc:
        print(f"plan refused: {exc}", file=sys.stderr)
        return 2
    if args.only:
        args.only = [name.strip() for name in args.only]  # as the plan's names are
        unknown = sorted(set(args.only) - set(plan.names))
        if unknown:
            print(f"plan refused: --only names not in the plan: {', '.join(unknown)}", file=sys.stderr)
            return 2

    try:
        with GraphClient("plan_client", num_threads=3) as client:
            scene = None
            time.sleep(0.5)  # discovery: is ground truth on the graph?
            if contract.LWR_GROUND_TRUTH_TCP_POSE in client.graph()[1]:
                scene = load_scene(args.scene)
            print(f"plan {plan.path}: {len(plan)} trajectories in {plan.frame}"
                  f"{', fixed roll' if args.fixed_roll else ''}{', with ground truth' if scene else ''}", flush=True)
            records = run_plan(client, plan, tool, args, scene)
    except GraphError as exc:
        print(f"plan: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"\nplan: {exc or 'interrupted'}", file=sys.stderr)
        return 130
    print()
    print("\n".join(table(records)))
    check = truth_check(records, args.distance_tolerance_mm or contract.TOLERANCE_MM,
                        args.angle_tolerance_deg or contract.TOLERANCE_DEG)
    print("\n".join(check.lines()))
    if args.json is not None:
        args.json.write_text(json.dumps(records, indent=2))
        print(f"records: {args.json}")
    return exit_code(records) if check.ok else 1


if __name__ == "__main__":
    sys.exit(main())
