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
plan running.

A plan made on the images (a Slicer markups file ``PLAN.mrk.json``, or a YAML plan in ``image``)
runs through the registration in force on ``/registration/result`` (``scripts/register``; refused
before the robot moves without one): each record adds ``predicted_tre_mm`` and
``total_target_error_bound_mm`` and, with ground truth, ``true_tre_mm`` and
``true_total_target_error_mm`` (DESIGN.md §10, :mod:`targeting_bringup.plan_image`); ``--slicer-out``
writes the achieved guide lines as Slicer Line markups in ``image``.

Exit 0 only when every trajectory CONVERGED (and, with ground truth, truly so); 1 otherwise, 2
for a bad plan, a plan in ``image`` without a registration, or no graph.

The moves between trajectories are open loop, through the calibration on
``/calibration/hand_eye`` and the tracker's current view of the plan's frame; the approach
roll is the one AlignTrajectory would choose (visibility margin combined with the joint
margin from ``/lwr/check_reach``), or with ``--fixed-roll`` the roll the guide has (the goal
then keeps it: the baseline that shows why the roll is chosen).
"""

from __future__ import annotations

import argparse
import collections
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
from targeting_bringup import plan_image
from targeting_bringup.graph_runner import move_to, true_base_T_tcp
from targeting_bringup.plan_records import (
    exit_code,
    failed_record,
    live_line,
    record_from_result,
    surgeon_table,
    table,
    truth_check,
)
from targeting_bringup.transit import TransitRouter
from targeting_core import contract, markups, se3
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
from targeting_interfaces.msg import HandEyeCalibration, RegistrationResult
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

ACHIEVED_FRAMES = 50
"""Tracker frames averaged for a trajectory's achieved guide line (``--slicer-out``)."""



DEFAULT_PLAN = "seeg_plan.yaml"
"""The default SEEG plan, in patient_drf (DESIGN.md §8)."""
DEFAULT_SLICER_PLAN = "seeg_plan.mrk.json"
"""The same plan as Slicer Line markups in ``image`` (DESIGN.md §10), run through the registration."""


def default_plan_path(name: str = DEFAULT_PLAN) -> pathlib.Path:
    """A plan file of ``targeting_bringup/config`` (source tree, else the install's share directory)."""
    here = pathlib.Path(__file__).resolve().parents[1] / "config" / name
    if here.is_file():
        return here
    return pathlib.Path(get_package_share_directory("targeting_bringup")) / "config" / name


def _law(text: str) -> contract.Law:
    try:
        return contract.Law.from_label(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="scripts/plan", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("plan", type=pathlib.Path, nargs="?", default=None,
                        help="plan YAML, or Slicer markups PLAN.mrk.json (Line markups in image; default: the "
                             "default SEEG plan, config/seeg_plan.yaml)")
    parser.add_argument("--json", type=pathlib.Path, default=None, metavar="OUT",
                        help="write the per-trajectory records to this JSON file")
    parser.add_argument("--slicer-out", type=pathlib.Path, default=None, metavar="ACHIEVED.mrk.json",
                        help="write the achieved guide lines as Slicer Line markups in image (a plan in image only)")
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
    registration: plan_image.Registration | None = None
    """The registration in force when the plan is in ``image`` (``plan`` is then its patient_drf
    version and ``image_plan`` the plan as made)."""
    image_plan: pl.Plan | None = None
    measure_achieved: bool = False
    """Measure each trajectory's achieved guide line with the tracker (``--slicer-out``)."""

    def __post_init__(self) -> None:
        calibration = self.client.latest(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, timeout=10.0)
        self.tcp_T_tool_hat = pose_msg_to_matrix(calibration.tcp_t_tool)
        self.drf_T_base_hat = pose_msg_to_matrix(calibration.drf_t_base)
        self.tcp_T_tip_hat = self.tcp_T_tool_hat @ self.tool.tool_T_tip
        self.kinematics = LwrKinematics.nominal()  # lwr_sim's model: how it will drive each move
        self.achieved: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._recent: dict[str, collections.deque] = {}
        if self.measure_achieved:
            for topic in (contract.TRACKER_TOOL_POSE, contract.TRACKER_PATIENT_DRF_POSE):
                self._recent[topic] = collections.deque(maxlen=4 * ACHIEVED_FRAMES)
                self.client.subscribe(PoseStamped, topic, self._recent[topic].append)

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
        truth = frame_T_tip_true = None
        if self.scene is not None:
            base_T_tcp_true = true_base_T_tcp(self.client, stamp_to_seconds(self.client.now()))
            frame_T_tip_true = self.scene.frame_T_loc(self.plan.frame) @ self.scene.loc_T_tip(base_T_tcp_true)
            truth = ln.line_errors(frame_T_tip_true, line)
        record = record_from_result(trajectory.name, result, time.monotonic() - started, truth)
        if self.registration is not None:
            record.update(self.surgeon_errors(trajectory.name, result, frame_T_tip_true))
        return record

    def surgeon_errors(self, name: str, result: Any, patient_T_tip_true: np.ndarray | None) -> dict:
        """The registration's share of a trajectory's target error (:mod:`plan_image`), and with
        ``measure_achieved`` the achieved line in ``image``."""
        planned = next(t for t in self.image_plan.trajectories if t.name == name)
        fields = plan_image.surgeon_errors(self.registration, planned, result.target_error_bound_mm, result.confidence)
        if patient_T_tip_true is not None:
            fields.update(plan_image.true_surgeon_errors(self.registration, self.scene.patient_T_image, planned,
                                                         patient_T_tip_true))
        if self.measure_achieved:
            image_T_tip = self.registration.image_T_patient() @ self.measured_patient_T_tip()
            self.achieved[name] = plan_image.achieved_lines_mm(planned, image_T_tip)
        return fields

    def measured_patient_T_tip(self) -> np.ndarray:
        """The guide tip in ``patient_drf`` as the tracker sees it now: the mean of the last
        :data:`ACHIEVED_FRAMES` frames that hold both the tool and the patient DRF."""
        deadline = time.monotonic() + 5.0
        while True:
            tools = {stamp_to_seconds(m.header.stamp): m for m in list(self._recent[contract.TRACKER_TOOL_POSE])}
            patients = {stamp_to_seconds(m.header.stamp): m
                        for m in list(self._recent[contract.TRACKER_PATIENT_DRF_POSE])}
            stamps = sorted(set(tools) & set(patients))[-ACHIEVED_FRAMES:]
            if len(stamps) >= ACHIEVED_FRAMES or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        if not stamps:
            raise GraphError("no tracker frame holds both the tool and the patient DRF: cannot measure the guide")
        poses = np.stack([se3.inverse(pose_stamped_to_matrix(patients[s])) @ pose_stamped_to_matrix(tools[s])
                          for s in stamps])
        return se3.average_poses(poses) @ self.tool.tool_T_tip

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
             out=sys.stdout, registration: plan_image.Registration | None = None) -> list[dict]:
    """Every selected trajectory of ``plan`` in order; prints one live line per trajectory. A
    plan in ``image`` runs in ``patient_drf`` through ``registration``; with ``--slicer-out``
    the achieved lines are written there."""
    goal_plan = plan if registration is None else plan_image.patient_plan(plan, registration)
    runner = PlanRunner(client, goal_plan, tool, args.clearance_mm * 1e-3, args.law, args.fixed_roll,
                        args.confidence, (args.distance_tolerance_mm, args.angle_tolerance_deg), args.timeout, scene,
                        args.final_approach_mm * 1e-3, registration, plan if registration else None,
                        args.slicer_out is not None)
    live = out.isatty()
    records = []
    for trajectory in goal_plan.trajectories:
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
    if args.slicer_out is not None:
        write_achieved(args.slicer_out, runner.achieved, plan)
    return records


def write_achieved(path: pathlib.Path, achieved: dict, plan: pl.Plan) -> None:
    """The achieved guide lines as Slicer Line markups in ``image`` (LPS mm)."""
    lines = [markups.LineMarkup(name, *achieved[name]) for name in plan.names if name in achieved]
    markups.write_lines(path, lines, description=f"achieved guide lines of {plan.path or 'the plan'}, measured by the "
                                                 f"tracker, in image (LPS) through the registration in force")
    print(f"achieved lines: {path} ({len(lines)} Slicer Line markups)", flush=True)


GROUND_TRUTH_DISCOVERY_S = 3.0
"""How long scripts/plan looks for the simulator's ground truth on the graph [s] (without it the
true errors are not reported: on hardware this wait is spent once)."""


def ground_truth_on_graph(client, wait_s: float = GROUND_TRUTH_DISCOVERY_S) -> bool:
    """Whether ``/lwr/ground_truth/tcp_pose`` is on the graph: seen within ``wait_s`` (discovery
    takes a moment; a fixed half-second sleep missed it once on a loaded machine)."""
    try:
        client.wait_until(lambda: contract.LWR_GROUND_TRUTH_TCP_POSE in client.graph()[1], wait_s,
                          contract.LWR_GROUND_TRUTH_TCP_POSE)
    except GraphError:
        return False
    return True


def registration_in_force(client) -> plan_image.Registration:
    """The registration on ``/registration/result``; GraphError when there is none."""
    try:
        msg = client.latest(RegistrationResult, contract.REGISTRATION_RESULT, timeout=3.0)
    except GraphError:
        raise GraphError(f"a plan in {contract.IMAGE} needs a registration in force ({contract.REGISTRATION_RESULT}): "
                         f"run scripts/register first") from None
    return plan_image.Registration(pose_msg_to_matrix(msg.patient_t_image),
                                   np.asarray(msg.image_fiducials_mm, dtype=float).reshape(-1, 3), float(msg.fle_mm),
                                   float(msg.fre_mm))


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
    if args.slicer_out is not None and plan.frame != contract.IMAGE:
        raise pl.PlanError(f"--slicer-out writes lines in {contract.IMAGE}: the plan must be in {contract.IMAGE}, "
                           f"not {plan.frame}")
    # The goals run in the plan's frame, or in patient_drf for an image plan: the checks are of
    # lengths and tolerances, the same in either.
    frame = contract.PATIENT_DRF if plan.frame == contract.IMAGE else plan.frame
    for trajectory in plan.trajectories:
        line = trajectory.line
        try:
            alignment_from_goal(frame, line.entry, frame, line.target, line.standoff_m * 1e3,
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
            scene = load_scene(args.scene) if ground_truth_on_graph(client) else None
            registration = registration_in_force(client) if plan.frame == contract.IMAGE else None
            print(f"plan {plan.path}: {len(plan)} trajectories in {plan.frame}"
                  f"{f' (registered, FRE {registration.fre_mm:.2f} mm)' if registration else ''}"
                  f"{', fixed roll' if args.fixed_roll else ''}{', with ground truth' if scene else ''}", flush=True)
            records = run_plan(client, plan, tool, args, scene, registration=registration)
    except GraphError as exc:
        print(f"plan: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"\nplan: {exc or 'interrupted'}", file=sys.stderr)
        return 130
    print()
    print("\n".join(table(records)))
    if surgeon := surgeon_table(records):
        print()
        print("\n".join(surgeon))
    check = truth_check(records, args.distance_tolerance_mm or contract.TOLERANCE_MM,
                        args.angle_tolerance_deg or contract.TOLERANCE_DEG)
    print("\n".join(check.lines()))
    if args.json is not None:
        args.json.write_text(json.dumps(records, indent=2))
        print(f"records: {args.json}")
    return exit_code(records) if check.ok else 1


if __name__ == "__main__":
    sys.exit(main())
