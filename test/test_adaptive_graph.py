"""The adaptive law on the real graph (issue 14): lwr_sim, tracker_sim and targeting in their
own processes, tracker noise and robot inaccuracy on, N^theta 40 and 90 deg about a fresh
random axis per goal.

The calibration is the scene's true one with the injected N on top, so the error the law
must learn is known. Each CONVERGED is judged by the simulator's ground truth. Targets: the
issue's medians (<= 4 moves at 40 deg, CONVERGED with <= 6 at 90 deg) over GOALS goals per N;
the result's calibration_correction_deg must say how far the calibration was off (N^theta,
within CORRECTION_SLACK_DEG). The paper's law at
90 deg is shown to fail on the same graph (it cannot contract beyond 60 deg).

Expected failures. The goals ask for confidence 0.999: a false CONVERGED among the 2 x GOALS
claims has probability <= 1 - 0.999^6 = 0.6 %; the test allows none, so that is its false
alarm rate from the stopping rule (the adaptive law does not change that rule). In the
ROS-free cell (test_adaptive.py, bench_adaptive) every goal at these N converged.

Fast settings as test_convergence_truth: motions at time scale 0.002, tracker at 400 Hz.
"""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest

from graph_harness import LiveGraph
from targeting_bringup.graph_runner import true_base_T_tcp
from targeting_core import contract, se3
from targeting_core.contract import Status
from targeting_core.ros_conversions import matrix_to_pose_stamped, stamp_to_seconds
from targeting_interfaces.action import IterativeTargeting

pytestmark = [pytest.mark.graph]

GOALS = 3
MEDIAN_MOVES = {40.0: 4, 90.0: 6}
"""The issue's targets for the adaptive law through the graph."""
CORRECTION_SLACK_DEG = 6.0
"""calibration_correction_deg is N^theta within this: the learnt X_hat is the effective one (the
arm's pose-dependent flange error, ~1 deg, is in it) and fixes only what the goal's few moves
observe (measured through the graph: within 5.3 deg of N)."""
FAST = {"lwr_sim": {"time_scale": 0.002},
        "tracker_sim": {"frame_rate_hz": 400.0},
        "targeting": {"tool_pose_timeout": 30.0}}


@pytest.fixture
def graph_client(tmp_path):
    """The graph with FAST settings, the scene's true calibration published, and a client."""
    with LiveGraph(tmp_path, nodes=("lwr_sim", "tracker_sim", "targeting"), extra_params=FAST) as live:
        live.publish_true_calibration()
        yield live.client, live.scene


def run_goal(client, scene, rng, injected_deg: float, goal_law: int):
    """One goal near the robot's start with N^theta about a random axis: the result and the
    tool's true (mm, deg) error when it ended."""
    client.set_parameters("targeting", {"injected_calibration_error_deg": injected_deg,
                                        "injected_calibration_error_axis": rng.normal(size=3).tolist()})
    home = true_base_T_tcp(client, stamp_to_seconds(client.now()))
    offset = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), math.radians(rng.uniform(1.0, 5.0))),
                           rng.uniform(-10.0, 10.0, 3) * 1e-3)
    loc_T_target = scene.loc_T_tool(home @ offset)
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(loc_T_target, contract.LOCALIZER),
                                   confidence=0.999, law=goal_law)
    result = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout=300.0).result
    loc_T_tool = scene.loc_T_tool(true_base_T_tcp(client, stamp_to_seconds(client.now())))
    true_mm, true_deg = se3.distance_mm_deg(loc_T_tool, loc_T_target)
    print(f"N {injected_deg:g} law {goal_law}: {Status(result.status).name} moves {result.iterations} "
          f"correction {result.calibration_correction_deg:.2f} deg | true {float(true_mm):.3f} mm "
          f"{float(true_deg):.4f} deg | {result.message}")
    return result, float(true_mm), float(true_deg)


def test_adaptive_converges_truly_where_the_papers_law_fails(graph_client):
    """GOALS adaptive goals (the node's default law) at 40 and at 90 deg, then one goal of the
    paper's law, asked for explicitly, at 90 deg: it must not converge, nor touch X_hat."""
    client, scene = graph_client
    for injected_deg, median_moves in MEDIAN_MOVES.items():
        rng = np.random.default_rng(int(injected_deg) + 3)
        outcomes = [run_goal(client, scene, rng, injected_deg, IterativeTargeting.Goal.LAW_DEFAULT)
                    for _ in range(GOALS)]
        for result, true_mm, true_deg in outcomes:
            assert result.status == Status.CONVERGED, result.message
            assert true_mm < contract.TOLERANCE_MM and true_deg < contract.TOLERANCE_DEG
            assert abs(result.calibration_correction_deg - injected_deg) < CORRECTION_SLACK_DEG
        assert statistics.median(r.iterations for r, _, _ in outcomes) <= median_moves
    result, _, _ = run_goal(client, scene, np.random.default_rng(5), 90.0, IterativeTargeting.Goal.LAW_PAPER)
    assert result.status != Status.CONVERGED
    assert result.calibration_correction_deg == 0.0
