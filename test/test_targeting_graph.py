"""The /targeting action server on the real graph: lwr_sim, tracker_sim and targeting in
their own processes, with tracker noise and robot inaccuracy on.

The test publishes the calibration itself (the scene's true X on /calibration/hand_eye,
transient-local, as the calibration node would; each case waits until /targeting has stored it);
the injected error N is set through the node's parameter, as the paper's runs do.
"""

from __future__ import annotations

import math
import signal
import threading

import numpy as np
import pytest

from graph_harness import LiveGraph
from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_stamped
from targeting_interfaces.action import IterativeTargeting, MoveToPose

pytestmark = [pytest.mark.graph, pytest.mark.slow]
Result = IterativeTargeting.Result
FAST = {"lwr_sim": {"time_scale": 0.02},
        "targeting": {"settle_samples": 30, "tool_pose_timeout": 3.0, "default_law": "paper",
                      "envelope_mm": 10000.0, "envelope_deg": 180.0}}
"""default_law 'paper' and no safety envelope: these tests reproduce the paper's law (its iteration
counts and divergence at N up to 55 deg, whose path leaves a 30 mm envelope; test_fuzz_graph
checks the envelope)."""


class Cell(LiveGraph):
    """lwr_sim, tracker_sim and targeting running, with a client on the same isolated domain."""

    def __init__(self, tmp_path, extra=None):
        super().__init__(tmp_path, nodes=("lwr_sim", "tracker_sim", "targeting"),
                         extra_params={**FAST, **(extra or {})})
        try:
            self.action = self.ros.wait_for_action_server(IterativeTargeting, contract.ITERATIVE_TARGETING, 20.0)
        except BaseException:
            self.close()
            raise

    def set_injected_error(self, angle_deg):
        self.client.set_parameters("targeting", {"injected_calibration_error_deg": float(angle_deg)})

    def send(self, loc_T_target, frame_id=contract.LOCALIZER, feedback=None, **fields):
        goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(loc_T_target, frame_id), **fields)
        return self.ros.wait(self.action.send_goal_async(goal, feedback_callback=feedback), timeout=10)

    def run(self, loc_T_target, timeout=120, **fields):
        handle = self.send(loc_T_target, **fields)
        assert handle.accepted
        return self.ros.wait(handle.get_result_async(), timeout=timeout).result

    def true_error(self, loc_T_target):
        mm, deg = se3.distance_mm_deg(self.scene.loc_T_tool(self.true_base_T_tcp()), loc_T_target)
        return float(mm), float(deg)


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    cell = Cell(tmp_path_factory.mktemp("targeting_graph"))
    yield cell
    cell.close()


def test_no_calibration_ends_the_goal(cell):
    result = cell.run(cell.target_near())
    assert result.status == Result.NO_CALIBRATION
    assert "calibrat" in result.message


@pytest.mark.parametrize("bad, field, match", [
    ("nan", None, "not finite"), ("quat", None, "unit quaternion"), ("frame", None, "frame_id"),
    (None, {"gain": 1.5}, "gain"), (None, {"translation_tolerance_mm": -1.0}, "tolerance"),
])
def test_malformed_goals_are_invalid(cell, bad, field, match):
    cell.publish_true_calibration()
    target = cell.target_near()
    goal = IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LWR_BASE if bad == "frame"
                                                                 else contract.LOCALIZER),
                                   **(field or {}))
    if bad == "nan":
        goal.target.pose.position.y = math.nan
    if bad == "quat":
        goal.target.pose.orientation.w = 2.0
    handle = cell.ros.wait(cell.action.send_goal_async(goal), timeout=10)
    result = cell.ros.wait(handle.get_result_async(), timeout=20).result
    assert result.status == Result.INVALID_GOAL
    assert match in result.message


@pytest.mark.parametrize("injected_deg", [0.0, 30.0])
def test_random_reachable_goals_converge_with_noise_and_robot_error(cell, injected_deg):
    cell.publish_true_calibration()
    cell.set_injected_error(injected_deg)
    rng = np.random.default_rng(int(injected_deg) + 1)
    for _ in range(2):
        target = cell.target_near(offset_mm=rng.uniform(-30, 30, 3), axis=rng.normal(size=3),
                                          angle_deg=rng.uniform(2, 10))
        result = cell.run(target)
        assert result.status == Result.CONVERGED, result.message
        assert result.translation_error_mm < 0.8 and result.rotation_error_deg < 0.05
        assert len(result.translation_error_history_mm) == result.iterations + 1
        true_mm, true_deg = cell.true_error(target)
        assert true_mm < 1.0 and true_deg < 0.1, (true_mm, true_deg)
    cell.set_injected_error(0.0)


def test_iterations_grow_with_injected_error_as_the_law_predicts(cell):
    cell.publish_true_calibration()
    counts = {}
    for injected in (10.0, 45.0):
        cell.set_injected_error(injected)
        target = cell.target_near(offset_mm=(25.0, 25.0, -10.0), axis=(1.0, -0.4, 0.3), angle_deg=12.0)
        result = cell.run(target)
        assert result.status == Result.CONVERGED, result.message
        counts[injected] = result.iterations
        # The rotation error contracts per move by about rho = 2 sin(N/2) (paper, linearised).
        rho = 2 * math.sin(math.radians(injected) / 2)
        history = np.asarray(result.rotation_error_history_deg)
        ratios = history[1:] / history[:-1]
        if len(ratios) >= 2 and injected >= 45.0:
            assert np.median(ratios[:3]) == pytest.approx(rho, abs=0.25)
    cell.set_injected_error(0.0)
    assert counts[45.0] > counts[10.0]


def test_second_goal_is_rejected_and_cancel_stops_the_robot(cell):
    cell.publish_true_calibration()
    cell.set_injected_error(50.0)
    target = cell.target_near(offset_mm=(40.0, 0.0, 0.0), angle_deg=15.0)
    feedback = []
    handle = cell.send(target, feedback=feedback.append)
    assert handle.accepted
    cell.ros.wait_until(lambda: len(feedback) >= 1, timeout=20, what="first feedback")
    second = cell.send(target)
    assert not second.accepted
    cell.ros.wait(handle.cancel_goal_async(), timeout=10)
    result = cell.ros.wait(handle.get_result_async(), timeout=30).result
    assert result.status == Result.CANCELED
    cell.set_injected_error(0.0)
    # The node serves the next goal after a cancel.
    assert cell.run(cell.target_near(offset_mm=(5.0, 5.0, 5.0), angle_deg=1.0)).status == Result.CONVERGED


def test_tilting_the_tool_out_of_view_ends_tool_not_visible(cell):
    cell.publish_true_calibration()
    # Turn the tool 60 deg away from the tracker's line of sight: corrections are clamped to
    # 20 deg each, so the markers leave the 42 deg visibility cone on the way there.
    away = cell.scene.tool_tilted(cell.true_base_T_tcp(), 60.0)
    result = cell.run(cell.scene.loc_T_tool(away))
    assert result.status == Result.TOOL_NOT_VISIBLE, result.message
    assert "NOT_VISIBLE" in result.message and result.iterations >= 1
    # Back in view, targeting works again.
    # The robot holds where the tool vanished: a tool that is not seen cannot be corrected.
    # Bring it back with the robot's own action; then targeting works again.
    robot = cell.ros.wait_for_action_server(MoveToPose, contract.MOVE_TO_POSE, 10)
    handle = cell.ros.wait(robot.send_goal_async(MoveToPose.Goal(
        target=matrix_to_pose_stamped(cell.scene.ready_base_T_tcp, contract.LWR_BASE))), timeout=10)
    assert cell.ros.wait(handle.get_result_async(), timeout=30).result.status == MoveToPose.Result.REACHED
    home = cell.scene.loc_T_tool(cell.scene.ready_base_T_tcp)
    assert cell.run(home).status == Result.CONVERGED


def test_killed_robot_ends_robot_failed(tmp_path):
    cell = Cell(tmp_path, extra={"targeting": {"settle_samples": 30, "tool_pose_timeout": 3.0, "motion_timeout": 3.0,
                                               "robot_server_timeout": 1.0}})
    try:
        cell.publish_true_calibration()
        cell.set_injected_error(55.0)
        target = cell.target_near(offset_mm=(30.0, 10.0, 0.0), angle_deg=10.0)
        moving = threading.Event()
        handle = cell.send(target, feedback=lambda _feedback: moving.set())
        assert handle.accepted
        assert moving.wait(20.0), "no feedback: the goal did not start"
        cell.graph.processes["lwr_sim"].send_signal(signal.SIGKILL)
        result = cell.ros.wait(handle.get_result_async(), timeout=60).result
        assert result.status in (Result.ROBOT_FAILED, Result.TOOL_NOT_VISIBLE), result.message
    finally:
        cell.graph.processes.pop("lwr_sim", None)
        cell.close()
