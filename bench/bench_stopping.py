"""The stopping rule against the truth: the paper's point estimate of 50 frames vs the
confidence-bound rule with sequential looks (issue 13), side by side.

ROS-free (:mod:`targeting_core.cell`):

* one-measurement trials near the tolerance (:func:`targeting_core.cell.stop_trials`, the
  Monte-Carlo of ``test_stopping_rule``) to >= 10,000 stops: the rate of false CONVERGED;
* whole goals on a :class:`~targeting_core.cell.SimulatedCell` at N^theta 0 and 40 deg
  (random axes, the same goals for both rules): tracker frames and corrective moves per
  goal, the false-CONVERGED rate, and a modelled real-time wall time per goal — each move
  the paper's ~3 s motion, each frame 1/100 s of the Certus.

Through the graph (lwr_sim, tracker_sim at its real 100 Hz, targeting; motions at the
targeting bench's time scale, the scene's true calibration, N^theta set on the node):
frames and measured wall time per goal, and the false-CONVERGED rate against the
simulator's ground truth, for ``stopping_rule`` 'point' with ``settle_samples`` 50 vs 'bound'.
"""

from __future__ import annotations

import statistics
import tempfile

import numpy as np
import scipy.stats

from bench.common import Row, goal_graph, graph_goal, side_by_side, wall_time_row
from targeting_core import contract, law
from targeting_core.cell import SimulatedCell, stop_trials
from targeting_core.loop import LoopConfig, run_targeting

NAME = "stopping"
MOTION_S = 3.0
"""Duration of one corrective motion of the real LWR 4+ (the paper's figure; lwr_sim's
``min_motion_duration`` in real time)."""
TRACKER_HZ = 100.0
"""Frame rate of the real Certus (tracker_sim's default)."""
POINT_FRAMES = 50
RULES = {
    f"point-{POINT_FRAMES}": LoopConfig(point_estimate=True, min_samples=POINT_FRAMES, max_samples=POINT_FRAMES),
    "bound": LoopConfig(),
}
INJECTED_DEG = (0.0, 40.0)
TIME_SCALE = 0.001


def upper_rate(false: int, total: int, level: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound of a rate from ``false`` of ``total``."""
    if total == 0:
        return 1.0
    return 1.0 if false >= total else float(scipy.stats.beta.ppf(level, false + 1, total - false))


def _rate_note(false: int, total: int, what: str) -> str:
    return f"{false} of {total} {what}, 95% upper bound {upper_rate(false, total):.2g}"


def _claim(config: LoopConfig, false: int, claims: int) -> dict:
    """The bound rule's target: at most 1 - confidence of its claims false. The paper's rule
    states no confidence: its rate is shown without a target."""
    if config.point_estimate:
        return {}
    return {"target": f"<= {1 - config.confidence:.2g}", "met": false <= (1 - config.confidence) * claims}


# --------------------------------------------------------------------------- ROS-free

def stop_rate_rows(min_stops: int) -> list[Row]:
    rows = []
    for rule, config in RULES.items():
        stops = false = trials = 0
        seed = 0
        while stops < min_stops:
            batch = stop_trials(2_000, config, seed=1_000 + seed)
            stops, false, trials, seed = stops + batch.stops, false + batch.false, trials + 2_000, seed + 1
        rows.append(Row(NAME, f"one measurement near tolerance, {rule}: false-CONVERGED rate", false / stops, "",
                        **_claim(config, false, stops),
                        note=f"ROS-free; {_rate_note(false, stops, 'stops')} ({trials} trials)"))
    return rows


def cell_goals(count: int, config: LoopConfig, injected_deg: float, seed: int) -> list[tuple]:
    """(status, moves, frames, true_mm, true_deg) of ``count`` goals, each on its own cell
    with N^theta about a random axis; the same seed gives the same goals for any rule."""
    rng = np.random.default_rng(seed)
    outcomes = []
    for i in range(count):
        cell = SimulatedCell(seed=seed * 100_000 + i)
        x_hat = law.inject_calibration_error(cell.tcp_T_tool, injected_deg, rng.normal(size=3))
        target = cell.target_near_start(mm=rng.uniform(5, 30), deg=rng.uniform(1, 8), axis=rng.normal(size=3))
        outcome = run_targeting(target, x_hat, config, cell.measure, cell.move)
        outcomes.append((outcome.status, outcome.iterations, outcome.frames, *cell.true_error(target)))
    return outcomes


def goal_rows(outcomes: list[tuple], config: LoopConfig, rule: str, injected_deg: float, where: str,
              wall_s: list[float] | None = None) -> list[Row]:
    """Frames, moves, false-CONVERGED rate (and wall time) per goal of one rule at one N."""
    label = f"N^theta {injected_deg:g} deg, {rule}"
    converged = [o for o in outcomes if o[0] == contract.Status.CONVERGED]
    false = sum(mm >= config.tolerance_mm or deg >= config.tolerance_deg for _, _, _, mm, deg in converged)
    frames = statistics.mean(o[2] for o in outcomes)
    moves = statistics.mean(o[1] for o in outcomes)
    rows = [
        Row(NAME, f"{label}: tracker frames per goal", frames, "", note=f"{where}; mean of {len(outcomes)} goals"),
        Row(NAME, f"{label}: corrective moves per goal", moves, "", note=f"{where}; mean"),
        Row(NAME, f"{label}: false-CONVERGED rate", false / max(len(converged), 1), "", **_claim(config, false,
            len(converged)), note=f"{where}; {_rate_note(false, len(converged), 'CONVERGED')}; "
                                  f"{len(converged)}/{len(outcomes)} converged; true error from the simulator"),
    ]
    rows.append(wall_time_row(NAME, label, where, MOTION_S, TRACKER_HZ, TIME_SCALE, wall_s, moves, frames))
    return rows


def cell_rows(goals: int) -> list[Row]:
    rows = []
    for injected in INJECTED_DEG:
        rows += side_by_side([goal_rows(cell_goals(goals, config, injected, seed=int(injected) + 7), config, rule,
                                        injected, "ROS-free cell") for rule, config in RULES.items()])
    return rows


# --------------------------------------------------------------------------- the graph

def graph_rows(goals: int) -> list[Row]:
    rows = []
    targeting = {"settle_samples": contract.SETTLE_SAMPLES, "max_samples": contract.MAX_SAMPLES,
                 "tool_pose_timeout": 5.0}
    with tempfile.TemporaryDirectory() as run_dir, goal_graph(run_dir, TIME_SCALE, TRACKER_HZ, targeting) as live:
        home = live.true_base_T_tcp()
        for injected in INJECTED_DEG:
            per_rule = []
            for rule, config in RULES.items():
                stopping_rule = "point" if config.point_estimate else "bound"
                live.client.set_parameters("targeting", {"injected_calibration_error_deg": injected,
                                                         "stopping_rule": stopping_rule})
                rng = np.random.default_rng(int(injected) + 11)  # the same goals for both rules
                outcomes, walls = [], []
                for _ in range(goals):
                    outcome, wall = graph_goal(live, home, rng,
                                               settle_samples=POINT_FRAMES if config.point_estimate else 0)
                    outcomes.append(outcome)
                    walls.append(wall)
                per_rule.append(goal_rows(outcomes, config, rule, injected, "graph", walls))
            rows += side_by_side(per_rule)
    return rows


def run(quick: bool = False) -> list[Row]:
    return stop_rate_rows(1_000 if quick else 10_000) + cell_rows(20 if quick else 200) + graph_rows(1 if quick else 5)
