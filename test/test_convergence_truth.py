"""CONVERGED against the truth on the real graph (issue 13).

lwr_sim, tracker_sim and targeting run in their own processes with the default tracker noise
and robot inaccuracy, and N^theta = 40 deg about a fresh random axis per goal. Every
CONVERGED claim is judged by the simulator's ground truth (/lwr/ground_truth/tcp_pose through
the scene's true frames), never by what the loop measured.

Calibration: the scene's true one on /calibration/hand_eye, with the injected N on top. The
claim under test is about the truth, so the calibration error is the known N alone (an
estimated calibration would add an unknown one, which the claim does not cover either way:
the loop measures the tool, not the calibration).

Expected failures. At confidence c the rule claims each CONVERGED is false with probability
at most 1 - c. The goals ask for c = 0.999, so two or more of the GOALS = 20 claims are false
with probability at most P(Bin(20, 0.001) >= 2) = 1.9e-4; each test allows one. (The rule is
conservative — ``make bench`` measures 2 false of 10,362 one-measurement stops at c = 0.95 —
so even one is unlikely.) A rule with 25 % false claims fails a test with probability 0.98:
the paper's 50-frame point estimate has 28 % at N^theta = 40 deg in the simulated cell.

Fast settings: motions at time scale 0.002, the tracker at 400 Hz (the graph delivers
150-200 frames/s on two cores), a generous tool_pose_timeout so that a loaded machine
slows a goal rather than ending it TOOL_NOT_VISIBLE.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from graph_harness import LiveGraph
from targeting_bringup.graph_runner import true_base_T_tcp
from targeting_core import contract, se3
from targeting_core.contract import Status
from targeting_core.ros_conversions import matrix_to_pose_stamped, stamp_to_seconds
from targeting_interfaces.action import IterativeTargeting

pytestmark = [pytest.mark.graph, pytest.mark.slow]

GOALS = 20
INJECTED_DEG = 40.0
CONFIDENCE = 0.999
ALLOWED_FALSE = 1
"""False claims allowed of GOALS: more happen with probability <= 1.9e-4 (module docstring)."""
MIN_CONVERGED = 16
"""The rule must also stop: a rule that never converges makes no false claim."""
FAST = {"lwr_sim": {"time_scale": 0.002},
        "tracker_sim": {"frame_rate_hz": 400.0},
        "targeting": {"settle_samples": contract.SETTLE_SAMPLES, "max_samples": contract.MAX_SAMPLES,
                      "stopping_rule": "bound", "injected_calibration_error_deg": INJECTED_DEG,
                      "tool_pose_timeout": 30.0, "default_law": "adaptive"}}
"""The node's default law, the adaptive one: the claim under test belongs to the stopping rule, which
judges the measurement whatever law made the moves, and the adaptive law reaches the stops in ~3 moves
where the paper's needs ~14 at 40 deg (test_targeting_graph runs the paper's law through the graph)."""


def run_goals(live, seed: int, rotation_tolerance_deg: float) -> list[tuple]:
    """GOALS targets near the robot's start pose, each with a fresh random axis of N; per
    goal the result and the tool's true (mm, deg) error when it ended."""
    client, scene = live.client, live.scene
    live.publish_true_calibration()
    home = true_base_T_tcp(client, 0.0)
    rng = np.random.default_rng(seed)
    outcomes = []
    for _ in range(GOALS):
        client.set_parameters("targeting", {"injected_calibration_error_axis": rng.normal(size=3).tolist()})
        offset = se3.make_pose(se3.axis_angle_rotation(rng.normal(size=3), math.radians(rng.uniform(0.5, 2.0))),
                               rng.uniform(-5.0, 5.0, 3) * 1e-3)
        loc_T_target = scene.loc_T_tool(home @ offset)
        goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(loc_T_target, contract.LOCALIZER),
                                       rotation_tolerance_deg=rotation_tolerance_deg, confidence=CONFIDENCE)
        result = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout=300.0).result
        loc_T_tool = scene.loc_T_tool(true_base_T_tcp(client, stamp_to_seconds(client.now())))
        true_mm, true_deg = se3.distance_mm_deg(loc_T_tool, loc_T_target)
        outcomes.append((result, float(true_mm), float(true_deg)))
    return outcomes


def check_claims(outcomes: list[tuple], rotation_tolerance_deg: float) -> None:
    for result, true_mm, true_deg in outcomes:  # shown when the test fails
        print(f"{Status(result.status).name:16s} moves {result.iterations:3d} frames {result.frames:5d} | true "
              f"{true_mm:.3f} mm {true_deg:.4f} deg | bound {result.translation_error_bound_mm:.3f} mm "
              f"{result.rotation_error_bound_deg:.4f} deg | {result.message}")
    converged = [(r, mm, deg) for r, mm, deg in outcomes if r.status == Status.CONVERGED]
    assert len(converged) >= MIN_CONVERGED, f"only {len(converged)} of {GOALS} goals converged"
    false = [(mm, deg) for _, mm, deg in converged if mm >= contract.TOLERANCE_MM or deg >= rotation_tolerance_deg]
    assert len(false) <= ALLOWED_FALSE, f"{len(false)} CONVERGED goals truly outside tolerance: {false}"
    for result, _, _ in converged:
        assert result.confidence == pytest.approx(CONFIDENCE)
        assert result.translation_error_mm <= result.translation_error_bound_mm < contract.TOLERANCE_MM
        assert result.rotation_error_deg <= result.rotation_error_bound_deg < rotation_tolerance_deg
        assert result.frames >= result.samples >= contract.SETTLE_SAMPLES


@pytest.fixture
def graph_client(tmp_path, request):
    """The graph with FAST settings (and the tracker parameters of ``request.param``) and a
    client on its private domain."""
    tracker = {**FAST["tracker_sim"], **getattr(request, "param", {})}
    with LiveGraph(tmp_path, nodes=("lwr_sim", "tracker_sim", "targeting"),
                   extra_params={**FAST, "tracker_sim": tracker}) as live:
        yield live


def test_every_converged_goal_is_truly_within_tolerance(graph_client):
    check_claims(run_goals(graph_client, seed=13, rotation_tolerance_deg=contract.TOLERANCE_DEG),
                 contract.TOLERANCE_DEG)


DRIFT = {"noise_correlation_time_s": 0.5, "noise_correlated_fraction": 0.5}
DRIFT_TOLERANCE_DEG = 0.5
"""Half of the marker variance drifts with a 0.5 s correlation time. A measurement's window
(at most max_samples = 320 frames, 0.8 s at 400 Hz) averages little of the drift away, so the
rotation noise of a mean stays near the drift's own and 0.05 deg cannot be confirmed within
the frame cap (test_stopping_rule in targeting_core shows the limit ROS-free): in the
simulated cell at 0.999, 0.4 deg is not confirmed within 320 frames either, 0.5 deg is."""


@pytest.mark.parametrize("graph_client", [DRIFT], indirect=True)
def test_with_drifting_tracker_noise_every_converged_goal_is_truly_within_tolerance(graph_client):
    check_claims(run_goals(graph_client, seed=14, rotation_tolerance_deg=DRIFT_TOLERANCE_DEG), DRIFT_TOLERANCE_DEG)
