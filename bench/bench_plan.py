"""Surgical plans on the graph: time per trajectory at real-time robot speed, and how many
trajectories lose the tool (TOOL_NOT_VISIBLE) with the roll chosen vs. the roll kept.

1. The default plan (config/seeg_plan.yaml) at ``time_scale`` 1 (real-time motions, the
   robot's kinematic error and the tracker's noise on, the scene's true calibration published
   instead of running the automatic one): per trajectory the wall time from the retreat out of
   the previous one to AlignTrajectory's result, its status and true errors.
2. At the default fast time scale: the default plan and random 12-line plans on the phantom's
   upper half, once with the roll chosen and once with ``fixed_roll`` (the roll of the approach
   pose kept), counting TOOL_NOT_VISIBLE. A random line is kept only when the arm can reach it
   with some roll that keeps the tool in view (targeting_bringup.plan_check, offline), so that
   a lost tool is the roll's doing, not the line's.
3. Offline, with the tracker model and the nominal kinematics (no graph), the same count over
   more random plans: lines with no feasible roll at the fixed one vs. at the best one.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

import numpy as np

from bench.common import Row

PLAN_SEED = 15


def _run(plan, time_scale: float | None, fixed_roll: bool) -> list[dict]:
    """One graph (lwr_sim, tracker_sim, targeting) running ``plan`` through scripts/plan's runner."""
    import io

    from graph_harness import LiveGraph
    from targeting_bringup import plan_cli
    from targeting_core import contract
    from targeting_core import line as ln
    from targeting_interfaces.action import AlignTrajectory

    params = {"lwr_sim": {"time_scale": time_scale}} if time_scale is not None else {}
    args = plan_cli.build_parser().parse_args(["--fixed-roll"] if fixed_roll else [])
    with tempfile.TemporaryDirectory() as run_dir, LiveGraph(run_dir, nodes=("lwr_sim", "tracker_sim", "targeting"),
                                                             extra_params=params, client_name="bench_plan") as live:
        live.publish_true_calibration()
        live.ros.wait_for_action_server(AlignTrajectory, contract.ALIGN_TRAJECTORY, 30.0)
        return plan_cli.run_plan(live.client, plan, ln.load_tool_definition(), args, live.scene, out=io.StringIO())


def _random_plans(count: int, scene, checker, rng):
    from targeting_bringup.plan_check import random_plan
    from targeting_core import plan as pl
    from targeting_core import se3

    base_T_patient = checker.base_T_frame("patient_drf")
    patient_T_base = se3.inverse(base_T_patient)
    head_base = pl.Head(base_T_patient[:3, :3] @ scene.phantom.center + base_T_patient[:3, 3], scene.phantom.radius_m)

    def feasible(trajectory) -> bool:
        return checker.check(trajectory, base_T_frame=np.eye(4)).best is not None

    plans = []
    for _ in range(count):
        in_base = random_plan(head_base, "localizer", [0.0, 0.0, 1.0], 12, rng, accept=feasible)
        plans.append(pl.Plan("patient_drf", pl.Head(scene.phantom.center, scene.phantom.radius_m),
                             tuple(pl.Trajectory(t.name, t.line.transformed(patient_T_base))
                                   for t in in_base.trajectories)))
    return plans


def _offline(scene, checker, rng, count: int) -> tuple[int, int, int]:
    """Lines (reachable with some roll) and how many have no feasible roll: at the fixed roll, at the best."""
    from targeting_bringup.plan_check import random_plan
    from targeting_core import plan as pl

    base_T_patient = checker.base_T_frame("patient_drf")
    head_base = pl.Head(base_T_patient[:3, :3] @ scene.phantom.center + base_T_patient[:3, 3], scene.phantom.radius_m)
    lines = fixed_lost = best_lost = 0
    for _ in range(count):
        plan = random_plan(head_base, "localizer", [0.0, 0.0, 1.0], 12, rng)
        for trajectory in plan.trajectories:
            check = checker.check(trajectory, base_T_frame=np.eye(4))
            if not check.reachable:
                continue
            lines += 1
            fixed_lost += not check.fixed.feasible
            best_lost += check.best is None
    return lines, fixed_lost, best_lost


def _lost(records: list[dict]) -> int:
    return sum(r["status"] == "TOOL_NOT_VISIBLE" for r in records)


def _failures(records: list[dict]) -> str:
    """The trajectories that did not converge, with their status and message (shortened)."""
    failed = [f"{r['name']} {r['status']}: {r['message'][:120]}" for r in records if r["status"] != "CONVERGED"]
    return ("; failed: " + " | ".join(failed)) if failed else ""


def run(quick: bool = False) -> list[Row]:
    from targeting_bringup import plan_cli
    from targeting_bringup.plan_check import PlanChecker
    from targeting_core import plan as pl
    from tracker_sim.scene import load_scene

    scene = load_scene()
    checker = PlanChecker(scene)
    default = pl.load_plan(plan_cli.default_plan_path())
    timed = pl.Plan(default.frame, default.head, default.trajectories[:3]) if quick else default
    rng = np.random.default_rng(PLAN_SEED)
    random_plans = _random_plans(1, scene, checker, rng)
    real_time = _run(timed, 1.0, False)
    chosen = {"default": _run(default, None, False)}
    fixed = {"default": _run(default, None, True)}
    if not quick:
        chosen["random"] = _run(random_plans[0], None, False)
        fixed["random"] = _run(random_plans[0], None, True)
    lines, fixed_lost, best_lost = _offline(scene, checker, rng, 3 if quick else 10)

    times = [r["time_s"] for r in real_time]
    converged = [r for r in real_time if r["status"] == "CONVERGED"]
    true_entry = max((r.get("true_entry_error_mm", float("nan")) for r in converged), default=float("nan"))
    true_angle = max((r.get("true_angle_error_deg", float("nan")) for r in converged), default=float("nan"))
    median = statistics.median(times) if times else float("nan")
    rows = [
        Row("plan", "time per trajectory, median (time_scale 1)", median, "s", "<= 30", median <= 30.0,
            f"{len(times)} trajectories of the default plan; min {min(times):.1f}, max {max(times):.1f} s; "
            "includes retreat, around the head, approach"),
        Row("plan", "trajectories CONVERGED (time_scale 1)", len(converged), "", f"= {len(real_time)}",
            len(converged) == len(real_time), "default plan, noise and robot error on" + _failures(real_time)),
        Row("plan", "true entry error, worst CONVERGED", true_entry, "mm", "<= 0.8", bool(true_entry <= 0.8)),
        Row("plan", "true angle error, worst CONVERGED", true_angle, "deg", "<= 0.05", bool(true_angle <= 0.05)),
    ]
    for name in chosen:
        n = len(chosen[name])
        rows += [Row("plan", f"TOOL_NOT_VISIBLE, roll chosen ({name} plan)", _lost(chosen[name]), f"of {n}", "= 0",
                     _lost(chosen[name]) == 0,
                     f"{sum(r['status'] == 'CONVERGED' for r in chosen[name])}/{n} CONVERGED"
                     + _failures(chosen[name])),
                 Row("plan", f"TOOL_NOT_VISIBLE, roll kept ({name} plan)", _lost(fixed[name]), f"of {n}", "",
                     None, f"--fixed-roll baseline; {sum(r['status'] == 'CONVERGED' for r in fixed[name])}/{n} "
                           "CONVERGED" + _failures(fixed[name]))]
    rows += [Row("plan", "random lines without a feasible roll: best roll (offline)", best_lost, f"of {lines}", "",
                 None, "tracker model + nominal kinematics; lines reachable at some roll"),
             Row("plan", "random lines losing the tool at the kept roll (offline)", fixed_lost, f"of {lines}", "",
                 None, "roll 0 from the ready pose's tip orientation")]
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    for row in run(parser.parse_args().quick):
        print(row)
