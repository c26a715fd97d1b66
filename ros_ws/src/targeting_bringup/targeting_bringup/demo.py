"""``make demo``: the main job, end to end on the default scene.

Bring up the graph with recording, calibrate automatically, register the planning images to
the patient as ``scripts/register`` does (pivot calibration of the pointer, the phantom's eight
fiducials touched by the simulated hand, paired-point registration), run the default surgical
plan made on the images (config/seeg_plan.mrk.json: 12 SEEG trajectories as Slicer Line markups
in ``image``, re-expressed through the registration, as ``scripts/plan`` runs it: retreat, around
the head, approach, AlignTrajectory) and print its tables — the true entry, target and angle
errors, and the surgeon's error (predicted TRE, total target error bound, true TRE and true total
target error) — writing the achieved lines as Slicer markups beside the bag; then four tool poses over the head
with injected calibration errors N^theta = 40 and 90 deg, all with the node's default law (the adaptive
one, which learns the calibration error from the goal's own moves), then one goal of the
paper's law at 90 deg, where it cannot converge — an EXPECTED failure, shown as such and
not counted against the demo (the paper's law is reproduced by scripts/sweep, make bench and
the graph tests). Print the table of results — the law, the final
errors as the tracker saw them with their upper confidence bounds, the *true* final errors
from the ground truth and the tracker frames each goal took — and the truth check (is every
CONVERGED goal truly within tolerance?), stop everything and point at the bag.
Exits non-zero if any goal not marked expected to fail does not converge, or a CONVERGED goal
is truly outside tolerance.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import sys
import time

import numpy as np

from targeting_bag import analysis
from targeting_core import contract, law, se3

PAPER_LIMIT_DEG = float(law.convergence_limit_deg(1.0))
"""Beyond this N^theta the paper's law cannot contract (law.convergence_limit_deg: 60 deg)."""
HEAD_CENTRE_IN_BASE = np.array([0.55, 0.0, 0.20])
"""Aim point of the injected-error goals' flange z axes in lwr_base [m], under the tool in the
ready pose (the guide's tip then stays 60 mm or more outside the scene's phantom head)."""


def seeg_plan(ready_base_T_tcp: np.ndarray, count: int = 4, standoff: float = 0.22,
              max_tilt_deg: float = 15.0) -> list[np.ndarray]:
    """Flange poses ``base_T_tcp`` whose z-axis points at the head centre from ``standoff``
    away, entry directions spread over a cone of ``max_tilt_deg`` around the vertical, each
    a tilt of the ready pose's orientation (flange z down) so the tool DRF keeps facing the
    tracker."""
    plan = []
    down = np.asarray(ready_base_T_tcp)[:3, :3]
    for i in range(count):
        tilt = math.radians(max_tilt_deg) * (0.4 + 0.6 * (i % 2))
        azimuth = 2.0 * math.pi * i / count
        tilt_axis = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
        tilt_rotation = se3.axis_angle_rotation(tilt_axis, tilt)
        rotation = tilt_rotation @ down
        position = HEAD_CENTRE_IN_BASE - rotation[:, 2] * standoff
        plan.append(se3.make_pose(rotation, position))
    return plan


def true_tool_error(loc_T_target, base_T_tcp_true, scene) -> tuple[float, float]:
    """Error between the target and where the tool really is (mm, deg), from ground truth."""
    loc_T_tool_true = scene.loc_T_drf @ scene.drf_T_base @ base_T_tcp_true @ scene.tcp_T_tool
    error_mm, error_deg = se3.distance_mm_deg(loc_T_tool_true, loc_T_target)
    return float(error_mm), float(error_deg)


@dataclasses.dataclass
class Row:
    """One goal of the demo: the result as the tracker saw it and the truth."""

    target: int
    injected_deg: float
    status: str
    iterations: int
    tracker_mm: float
    bound_mm: float
    tracker_deg: float
    bound_deg: float
    true_mm: float
    true_deg: float
    frames: int
    confidence: float
    law: str = "default"
    expected_failure: bool = False
    """The paper's law beyond its convergence limit: not converging is the expected outcome."""
    calibration_correction_deg: float = 0.0


TABLE_HEADER = ("target | N^theta deg | law      | status                      | iterations | tracker mm | bound mm "
                "| tracker deg | bound deg | true mm | true deg | frames | X_hat corrected deg")


def table(rows: list[Row]) -> list[str]:
    """The demo's table: a header, a rule and one line per goal."""
    lines = [TABLE_HEADER, "".join("+" if c == "|" else "-" for c in TABLE_HEADER)]
    for r in rows:
        status = f"{r.status} (expected)" if r.expected_failure and r.status != contract.Status.CONVERGED.name \
            else r.status
        lines.append(f"{r.target:6d} | {r.injected_deg:11.1f} | {r.law:8s} | {status:27s} | {r.iterations:10d} | "
                     f"{r.tracker_mm:10.3f} | {r.bound_mm:8.3f} | {r.tracker_deg:11.4f} | {r.bound_deg:9.4f} | "
                     f"{r.true_mm:7.3f} | {r.true_deg:8.4f} | {r.frames:6d} | {r.calibration_correction_deg:19.2f}")
    return lines


def truth_check(rows: list[Row], tol_mm: float = contract.TOLERANCE_MM,
                tol_deg: float = contract.TOLERANCE_DEG) -> analysis.TruthCheck:
    """Every CONVERGED goal's true error against the tolerances it was sent with."""
    converged = [r for r in rows if r.status == contract.Status.CONVERGED.name]
    outside = [analysis.describe_outside(f"target {r.target} at N = {r.injected_deg:g} deg", r.true_mm,
                                         r.true_deg, tol_mm, tol_deg)
               for r in converged if not analysis.truly_within(r.true_mm, r.true_deg, tol_mm, tol_deg)]
    return analysis.TruthCheck(len(converged), len(converged), outside)


def calibrate(client, timeout: float = 300.0):
    """Run the automatic calibration, one line per pose; returns the AutoCalibrate result."""
    from targeting_interfaces.action import AutoCalibrate

    def on_feedback(fb):
        print(f"  calibration pose {fb.pose_index + 1:2d}/{fb.poses_planned}: {fb.state:9s} "
              f"sampled {fb.poses_sampled}, skipped {fb.poses_skipped}", flush=True)

    return client.send_goal(AutoCalibrate, contract.AUTO_CALIBRATE, AutoCalibrate.Goal(), timeout,
                            on_feedback=on_feedback).result


def register(client):
    """``scripts/register`` on the phantom's fiducials; the registration in force afterwards."""
    from targeting_bringup import plan_cli, register_cli
    from targeting_core import markups

    args = register_cli.build_parser().parse_args([])
    fiducials = markups.load_fiducials(register_cli.default_fiducials_path())
    image_fle = register_cli.image_fle_mm(fiducials, None)
    print("registering the images to the patient (pivot calibration, touches, paired points) ...", flush=True)
    result = register_cli.register(client, args, fiducials, image_fle)
    print("\n".join(register_cli.table(result, image_fle)), flush=True)
    return plan_cli.registration_in_force(client)


def ground_truth(client) -> np.ndarray:
    """The simulator's newest true flange pose ``base_T_tcp``."""
    from geometry_msgs.msg import PoseStamped

    from targeting_core.ros_conversions import pose_stamped_to_matrix

    return pose_stamped_to_matrix(client.latest(PoseStamped, contract.LWR_GROUND_TRUTH_TCP_POSE, timeout=5.0))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="make demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--record", type=pathlib.Path, default=pathlib.Path("bags"),
                        help="folder for the MCAP bag (default: bags/)")
    parser.add_argument("--targets", type=int, default=4,
                        help="tool poses over the head run at each injected N^theta (default 4)")
    parser.add_argument("--injected-deg", type=float, nargs="+", default=[40.0, 90.0],
                        help="N^theta values to run the poses with, the node's default law (default 40 90; "
                             "the plan runs with N^theta = 0)")
    parser.add_argument("--plan", type=pathlib.Path, default=None,
                        help="surgical plan to run after calibration (default: config/seeg_plan.mrk.json, in image, "
                             "through the registration)")
    parser.add_argument("--no-plan", action="store_true", help="skip the surgical plan")
    parser.add_argument("--paper-failure-deg", type=float, default=90.0,
                        help="N^theta of the one goal of the paper's law shown failing (expected; 0: none; "
                             "default 90)")
    parser.add_argument("--config", type=pathlib.Path, default=None, help="bringup parameter file")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    from targeting_bringup import plan_cli
    from targeting_bringup.graph import Graph, NodeDied
    from targeting_bringup.graph_runner import move_to
    from targeting_bringup.target import send_goal
    from targeting_core import line as ln
    from targeting_core import plan as pl
    from targeting_core.ros_client import GraphClient
    from tracker_sim.scene import load_scene

    scene = load_scene()
    plan = seeg_plan(scene.ready_base_T_tcp, args.targets)
    targets = [scene.loc_T_drf @ scene.drf_T_base @ base_T_tcp @ scene.tcp_T_tool for base_T_tcp in plan]
    surgical_plan = None if args.no_plan else pl.load_plan(
        args.plan or plan_cli.default_plan_path(plan_cli.DEFAULT_SLICER_PLAN))
    in_image = surgical_plan is not None and surgical_plan.frame == contract.IMAGE
    plan_args = plan_cli.build_parser().parse_args([])
    started = time.monotonic()
    rows = []
    records: list[dict] = []
    graph = Graph(record_dir=args.record, config=args.config, log=lambda m: print(f"[bringup] {m}", flush=True))
    try:
        graph.start()
        if in_image and graph.bag_path is not None:
            plan_args.slicer_out = graph.bag_path / "achieved_lines.mrk.json"  # the achieved lines beside the bag
        with GraphClient("demo_client", num_threads=3) as client:
            ground_truth(client)  # subscribe now: the truth is read right after each goal
            print("calibrating (auto_calibrate) ...", flush=True)
            calibration = calibrate(client)
            if not calibration.success:
                print(f"calibration failed: {calibration.message}", file=sys.stderr)
                return 1
            cal = calibration.calibration
            print(f"calibration: {cal.method}, {cal.sample_count} samples, residual RMS "
                  f"{cal.translation_rms_mm:.3f} mm / {cal.rotation_rms_deg:.4f} deg", flush=True)
            registration = register(client) if in_image else None
            if surgical_plan is not None:
                print(f"plan {surgical_plan.path.name}: {len(surgical_plan)} trajectories in {surgical_plan.frame}",
                      flush=True)
                records = plan_cli.run_plan(client, surgical_plan, ln.load_tool_definition(), plan_args, scene,
                                            registration=registration)
                move_to(client, scene.ready_base_T_tcp)
            runs = [(injected, contract.Law.DEFAULT, list(enumerate(targets, 1))) for injected in args.injected_deg]
            if args.paper_failure_deg:
                runs.append((args.paper_failure_deg, contract.Law.PAPER, [(1, targets[0])]))
            for injected, goal_law, goals in runs:
                client.set_parameters("targeting", {"injected_calibration_error_deg": float(injected)})
                expected = goal_law == contract.Law.PAPER and abs(injected) > PAPER_LIMIT_DEG
                for index, loc_T_target in goals:
                    graph.check_alive()
                    print(f"target {index} with N = {injected:g} deg, law {goal_law.label}"
                          + (" (expected to fail: beyond the paper's limit)" if expected else "") + " ...", flush=True)
                    status, result = send_goal(client, loc_T_target, timeout=300.0, law=goal_law)
                    true_mm, true_deg = true_tool_error(loc_T_target, ground_truth(client), scene)
                    rows.append(Row(index, injected, contract.status_name(status), result.iterations,
                                    result.translation_error_mm, result.translation_error_bound_mm,
                                    result.rotation_error_deg, result.rotation_error_bound_deg,
                                    true_mm, true_deg, result.frames, result.confidence,
                                    goal_law.label, expected, result.calibration_correction_deg))
    except (NodeDied, TimeoutError, RuntimeError, ValueError) as exc:  # ValueError: a refused registration
        print(f"demo: {exc}", file=sys.stderr)
        graph.stop()
        return 1
    finally:
        graph.stop()

    return print_results(rows, records, graph.bag_path, time.monotonic() - started,
                         surgical_plan is not None)


def print_results(rows: list[Row], records: list[dict], bag_path, elapsed_s: float, planned: bool) -> int:
    """The plan's tables, the goals' table and the truth checks; the demo's exit code."""
    from targeting_bringup import plan_cli

    plan_check = plan_cli.truth_check(records)
    if records:
        print()
        print("\n".join(plan_cli.table(records)))
        print("\n".join(plan_check.lines()))
        if surgeon := plan_cli.surgeon_table(records):
            print("\n" + "\n".join(surgeon))
    print()
    print("\n".join(table(rows)))
    confidences = sorted({r.confidence for r in rows if r.confidence > 0})
    if confidences:
        print("bound: upper confidence bound of the error at " + ", ".join(f"{c:.0%}" for c in confidences)
              + " confidence; frames: tracker frames the goal measured")
    check = truth_check(rows)
    required = [r for r in rows if not r.expected_failure]
    failed_as_expected = sum(r.expected_failure and r.status != contract.Status.CONVERGED.name for r in rows)
    print("law: default = the node's default_law (adaptive); X_hat corrected: how far the law moved the "
          "calibration it started with")
    print(f"\n{check.converged}/{len(rows)} goals converged in {elapsed_s:.0f} s, "
          f"{sum(r.frames for r in rows)} tracker frames"
          + (f"; {failed_as_expected} goal(s) of the paper's law failed as expected beyond its "
             f"{PAPER_LIMIT_DEG:g} deg limit" if failed_as_expected else ""))
    print("\n".join(check.lines()))
    if bag_path is not None:
        print(f"bag: {bag_path}\nanalyse it with: scripts/analyse {bag_path}")
    converged_required = sum(r.status == contract.Status.CONVERGED.name for r in required)
    plan_ok = not planned or (plan_cli.exit_code(records) == 0 and plan_check.ok)
    return 0 if required and converged_required == len(required) and check.ok and plan_ok else 1


if __name__ == "__main__":
    sys.exit(main())
