"""The adaptive law against the paper's (issue 14), side by side at N^theta 0, 40, 90, 150 deg.

* Through the graph (lwr_sim with its kinematic error and repeatability, tracker_sim at
  100 Hz with its noise, targeting; the scene's true calibration with N about a random axis
  per goal, the same goals for both laws): corrective moves per goal (median), CONVERGED
  goals, CONVERGED goals truly within tolerance (the simulator's ground truth), measured wall
  time per goal — the issue's targets table.
* ROS-free (:class:`targeting_core.cell.SimulatedCell`, the loop and stopping rule of the
  node): the same per goal over more goals, with a modelled real-time wall time (the paper's
  ~3 s per motion, frames at the Certus' 100 Hz).
* Batch, eq. (8) model (:func:`targeting_core.sweep.simulate`): the Table 2 one-at-a-time
  sweep's N^theta_MAX for the adaptive law (the issue asks >= 170 deg), and the two estimator
  designs compared (weighted least squares, chosen; EKF) with tracker noise: convergence and
  median moves per N^theta.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time

import numpy as np

from bench.common import Row, goal_graph, graph_goal, side_by_side, wall_time_row
from targeting_core import adaptive, contract, law, sweep
from targeting_core.cell import SimulatedCell
from targeting_core.loop import LoopConfig, run_targeting
from targeting_study import perturbations as pert
from targeting_study import study as st

NAME = "adaptive"
INJECTED_DEG = (0.0, 40.0, 90.0, 150.0)
LAWS = {"paper": contract.Law.PAPER, "adaptive": contract.Law.ADAPTIVE}
TARGET_MEDIAN = {0.0: 2, 40.0: 4, 90.0: 6, 150.0: 8}
"""The issue's targets for the adaptive law's median corrective moves (CONVERGED at 90, 150)."""
MOTION_S = 3.0
"""One corrective motion of the real LWR 4+ (the paper's figure)."""
TRACKER_HZ = 100.0
TIME_SCALE = 0.001


def _summary_rows(label: str, where: str, outcomes: list[tuple], wall_s: list[float], modelled: bool,
                  law_name: str, injected: float) -> list[Row]:
    """(status, moves, frames, true_mm, true_deg) per goal -> the rows of one law at one N."""
    converged = [o for o in outcomes if o[0] == contract.Status.CONVERGED]
    truly = [o for o in converged if o[3] < contract.TOLERANCE_MM and o[4] < contract.TOLERANCE_DEG]
    moves = statistics.median(o[1] for o in outcomes)
    target = {}
    if law_name == "adaptive" and not modelled:  # the targets are through the graph
        target = {"target": f"<= {TARGET_MEDIAN[injected]}, all CONVERGED",
                  "met": moves <= TARGET_MEDIAN[injected] and len(converged) == len(outcomes)}
    statuses = ", ".join(f"{name} {count}" for name, count in sorted(
        {contract.Status(o[0]).name: sum(p[0] == o[0] for p in outcomes) for o in outcomes}.items()))
    rows = [Row(NAME, f"{label}: corrective moves per goal (median)", moves, "", **target,
                note=f"{where}; {statuses} of {len(outcomes)}; {len(truly)} CONVERGED truly within tolerance "
                     f"(ground truth); {statistics.mean(o[2] for o in outcomes):.0f} tracker frames per goal"),
            Row(NAME, f"{label}: CONVERGED truly within tolerance", len(truly) / len(outcomes), "",
                note=f"{where}; of {len(outcomes)} goals")]
    timing = (MOTION_S, TRACKER_HZ, TIME_SCALE)
    if modelled:
        rows.append(wall_time_row(NAME, label, where, *timing, moves=statistics.mean(o[1] for o in outcomes),
                                  frames=statistics.mean(o[2] for o in outcomes),
                                  extra=f"; compute {statistics.mean(wall_s) * 1e3:.0f} ms per goal"))
    else:
        rows.append(wall_time_row(NAME, label, where, *timing, wall_s=wall_s))
    return rows


# --------------------------------------------------------------------------- ROS-free

def cell_rows(goals: int) -> list[Row]:
    rows = []
    config = LoopConfig()
    for injected in INJECTED_DEG:
        per_law = []
        for law_name in LAWS:
            rng = np.random.default_rng(int(injected) + 21)  # the same goals for both laws
            outcomes, walls = [], []
            for i in range(goals):
                cell = SimulatedCell(seed=int(injected) * 1000 + i, repeatability_mm=0.05)
                x_hat = law.inject_calibration_error(cell.tcp_T_tool, injected, rng.normal(size=3))
                target = cell.target_near_start(mm=rng.uniform(5, 30), deg=rng.uniform(1, 8), axis=rng.normal(size=3))
                correction_law = adaptive.AdaptiveLaw(x_hat) if law_name == "adaptive" else None
                started = time.perf_counter()
                outcome = run_targeting(target, x_hat, config, cell.measure, cell.move, correction_law=correction_law)
                walls.append(time.perf_counter() - started)
                outcomes.append((outcome.status, outcome.iterations, outcome.frames, *cell.true_error(target)))
            per_law.append(_summary_rows(f"N^theta {injected:g} deg, {law_name}", "ROS-free cell", outcomes, walls,
                                         True, law_name, injected))
        rows += side_by_side(per_law)
    return rows


# --------------------------------------------------------------------------- batch

def _table2_cases(study: pert.Study):
    bases, targets = [], []
    for key in pert.PERTURBATIONS:
        b0, tg = study.poses(key, pert.grid_values(key))
        bases.append(b0)
        targets.append(tg)
    return np.concatenate(bases), np.concatenate(targets)


def batch_rows(n_step_deg: float) -> list[Row]:
    study = pert.STUDIES["scene"]
    base_T_tcp0, loc_T_target = _table2_cases(study)
    n_theta = np.arange(0.0, 180.0 + 1e-9, n_step_deg)
    started = time.perf_counter()
    its = sweep.simulate(base_T_tcp0[None], loc_T_target[None], pert.calibration_error(n_theta, study.n_axis)[:, None],
                         law="adaptive")
    elapsed = time.perf_counter() - started
    n_max = st.contiguous_max(n_theta, its >= 0)
    rows = [Row(NAME, "batch eq. (8), Table 2 sweep: N^theta_MAX, adaptive", n_max if n_max is not None else -1.0,
                "deg", ">= 170", n_max is not None and n_max >= 170.0,
                note=f"{its.shape[1]} cases x N^theta 0..180 step {n_step_deg:g} deg = {its.size} in {elapsed:.1f} s; "
                     f"moves max {int(its.max())}; the paper's law: 55.75-56.25 (scripts/sweep --paper)")]
    noise_mm = st.SINGLE_FRAME_NOISE_MM / math.sqrt(st.DEFAULT_NOISE_FRAMES)
    noise_deg = st.SINGLE_FRAME_NOISE_DEG / math.sqrt(st.DEFAULT_NOISE_FRAMES)
    compare = np.array([0.0, 40.0, 90.0, 150.0, 180.0])
    n_pose = pert.calibration_error(compare, study.n_axis)[:, None]
    for estimator in adaptive.ESTIMATORS:
        started = time.perf_counter()
        out = sweep.simulate(base_T_tcp0[None], loc_T_target[None], n_pose, law="adaptive", estimator=estimator,
                             noise_mm=noise_mm, noise_deg=noise_deg, seed=1)
        elapsed = time.perf_counter() - started
        for i, theta in enumerate(compare):
            ok = out[i] >= 0
            rows.append(Row(NAME, f"batch with noise, estimator {estimator}, N^theta {theta:g}: converged",
                            ok.mean(), "",
                            note=f"{ok.size} Table 2 cases, noise {noise_mm:.3g} mm / {noise_deg:.3g} deg per axis; "
                                 f"median moves {np.median(out[i][ok]) if ok.any() else float('nan'):g}; "
                                 f"{elapsed:.1f} s for the 5 N^theta"))
    return rows


# --------------------------------------------------------------------------- the graph

def graph_rows(goals: int) -> list[Row]:
    from targeting_bringup.graph_runner import move_to

    rows = []
    with tempfile.TemporaryDirectory() as run_dir, \
            goal_graph(run_dir, TIME_SCALE, TRACKER_HZ, {"tool_pose_timeout": 5.0}) as live:
        ready = live.scene.ready_base_T_tcp if live.scene.ready_base_T_tcp is not None else live.true_base_T_tcp()
        move_to(live.client, ready)
        home = live.true_base_T_tcp()
        for injected in INJECTED_DEG:
            live.client.set_parameters("targeting", {"injected_calibration_error_deg": injected})
            per_law = []
            for law_name, code in LAWS.items():
                rng = np.random.default_rng(int(injected) + 31)  # the same goals for both laws
                outcomes, walls = [], []
                for _ in range(goals):
                    outcome, wall = graph_goal(live, home, rng, law=int(code))
                    outcomes.append(outcome)
                    walls.append(wall)
                    move_to(live.client, ready)  # every goal starts from the ready pose, for both laws alike
                per_law.append(_summary_rows(f"N^theta {injected:g} deg, {law_name}", "graph", outcomes, walls, False,
                                             law_name, injected))
            rows += side_by_side(per_law)
    return rows


def run(quick: bool = False) -> list[Row]:
    return graph_rows(1 if quick else 5) + cell_rows(10 if quick else 100) + batch_rows(10.0 if quick else 1.0)
