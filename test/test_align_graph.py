"""Graph tests of targets held in a DRF frame, the bumped camera and AlignTrajectory: lwr_sim,
tracker_sim and targeting in their own processes (fast config, tracker noise and robot error on),
the scene's true calibration published as the calibration node would. Accuracy is judged
against the simulators' ground truth (the true flange pose and the scene), never against what
the loop measured.

* A target in ``localizer`` ends REFERENCE_MOVED when the camera is bumped during the goal; the
  same kind of goal held in ``patient_drf`` converges through a second bump, truly within
  tolerance in the patient's frame.
* A 3-trajectory plan in ``patient_drf`` converges with true entry, target, angle and depth
  errors within the tolerances; an unreachable trajectory in its middle fails with its status
  and the plan goes on (as does a goal with entry and target in different frames).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped

from targeting_bringup.graph import default_config
from targeting_bringup.graph_runner import publish_true_calibration, true_base_T_tcp
from targeting_core import contract, line, se3
from targeting_core.ros_conversions import matrix_to_pose_stamped, stamp_to_seconds
from targeting_interfaces.action import AlignTrajectory, IterativeTargeting
from targeting_interfaces.msg import TargetingIteration, TargetingResult
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph
Result = IterativeTargeting.Result
CONFIG = ("--ros-args", "--params-file", str(default_config()))
ROBOT = {"time_scale": 0.02}
TARGETING = {"robot_server_timeout": 30.0, "tool_pose_timeout": 3.0}
TOLERANCES = {"translation_tolerance_mm": 0.8, "rotation_tolerance_deg": 0.2}
"""Looser in rotation than the paper's 0.05 deg, which takes up to 320 frames a measurement with two
DRFs' noise: the graph tests stay short; the cell tests (test_reference, test_alignment) run the
defaults."""
LINE_TOLERANCES = (1.0, 0.2)
"""AlignTrajectory's distance [mm] and angle [deg] tolerances here (the same reason)."""
BUMP = {"fault_camera_move_after_s": 0.0, "fault_camera_move_mm": 2.0, "fault_camera_move_deg": 0.2}
"""A knocked camera: 2 mm and 0.2 deg (7 mm at the DRFs 2 m away), everything stays in view."""


def _start(ros, launch):
    scene = load_scene()
    processes = [launch("lwr_sim", "lwr_sim", params=ROBOT, args=CONFIG),
                 launch("tracker_sim", "tracker_sim", args=CONFIG),
                 launch("targeting_core", "targeting", params=TARGETING, args=CONFIG)]
    client = ros.client
    client.latest(PoseStamped, contract.TRACKER_PATIENT_DRF_POSE, timeout=40.0)
    publish_true_calibration(client, scene, subscribers=1, timeout=40.0)
    # The middleware acknowledges the calibration before the node's callback has stored it (on a
    # loaded machine that can take a while): a goal at the current pose says when it has.
    here = IterativeTargeting.Goal(target=matrix_to_pose_stamped(
        scene.loc_T_tool(true_base_T_tcp(client, 0.0)), contract.LOCALIZER), translation_tolerance_mm=50.0,
        rotation_tolerance_deg=10.0, max_iterations=1)
    deadline = time.monotonic() + 30.0
    while client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, here, timeout=60.0,
                           server_timeout=40.0).result.status == Result.NO_CALIBRATION:
        assert time.monotonic() < deadline, "the calibration never reached /targeting"
        time.sleep(0.5)
    return scene, client, processes


def _logs(processes) -> str:
    return "\n".join(f"---- {p.log()[-3000:]}" for p in processes)


def _goal_in(scene, frame: str, base_T_tcp: np.ndarray) -> IterativeTargeting.Goal:
    """The tool pose of ``base_T_tcp`` as a target in ``frame`` (from the scene's truth)."""
    frame_T_tool = scene.frame_T_loc(frame) @ scene.loc_T_tool(base_T_tcp)
    return IterativeTargeting.Goal(target=matrix_to_pose_stamped(frame_T_tool, frame),
                                   law=IterativeTargeting.Goal.LAW_PAPER, **TOLERANCES)


def _bumped_during(client, goal, iterations: list) -> IterativeTargeting.Result:
    """Send ``goal``; once its first correction was decided (the target is 12 mm away: it is
    not reached at once), bump the camera: it jumps during that correction's move."""
    outcome: dict = {}
    count = len(iterations)
    worker = threading.Thread(target=lambda: outcome.setdefault("value", client.send_goal(
        IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout=90.0, server_timeout=40.0)))
    worker.start()
    client.wait_until(lambda: len(iterations) > count or not worker.is_alive(), 60.0, "the goal's first iteration")
    assert worker.is_alive(), "the goal ended before its first correction"
    client.set_parameters("tracker_sim", BUMP)
    worker.join(100.0)
    return outcome["value"].result


def test_a_bumped_camera_ends_a_localizer_goal_and_a_patient_goal_converges_through_it(ros, launch):
    scene, client, processes = _start(ros, launch)
    iterations = client.collect(TargetingIteration, contract.TARGETING_ITERATION)
    try:
        offset = se3.make_pose(se3.axis_angle_rotation([0.3, 1.0, 0.2], math.radians(3.0)), [0.012, -0.008, 0.006])
        moved = _bumped_during(client, _goal_in(scene, contract.LOCALIZER, scene.ready_base_T_tcp @ offset),
                               iterations)
        assert moved.status == Result.REFERENCE_MOVED, moved.message
        assert "base_drf moved" in moved.message

        planned = scene.ready_base_T_tcp @ se3.inverse(offset)
        goal = _goal_in(scene, contract.PATIENT_DRF, planned)
        result = _bumped_during(client, goal, iterations)
        assert result.status == Result.CONVERGED, result.message
        assert result.iterations >= 1
        # Truth: the tool in the patient's frame (both fixed to the world; the camera is not).
        true_patient_T_tool = scene.frame_T_loc(contract.PATIENT_DRF) @ scene.loc_T_tool(
            true_base_T_tcp(client, stamp_to_seconds(client.now())))
        error_mm, error_deg = se3.distance_mm_deg(true_patient_T_tool, scene.frame_T_loc(contract.PATIENT_DRF)
                                                  @ scene.loc_T_tool(planned))
        assert float(error_mm) < TOLERANCES["translation_tolerance_mm"], float(error_mm)
        assert float(error_deg) < TOLERANCES["rotation_tolerance_deg"], float(error_deg)
    except BaseException:
        print(_logs(processes))
        raise
    for process in processes:
        assert process.returncode is None, process.log()[-2000:]


def _line_near(scene, base_T_tcp: np.ndarray, offset: np.ndarray, standoff_mm: float = 10.0,
               depth_mm: float = 60.0) -> line.Line:
    """A line in ``patient_drf`` whose tip place is ``offset`` from the true tip at ``base_T_tcp``."""
    patient_T_tip = scene.patient_T_tip(base_T_tcp) @ offset
    direction = patient_T_tip[:3, 2]
    entry = patient_T_tip[:3, 3] + standoff_mm * 1e-3 * direction
    return line.Line(entry, entry + depth_mm * 1e-3 * direction, standoff_mm * 1e-3)


def _align_goal(plan: line.Line, name: str, tolerances: tuple[float, float]) -> AlignTrajectory.Goal:
    def point(xyz):
        msg = PointStamped()
        msg.header.frame_id = contract.PATIENT_DRF
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in xyz)
        return msg

    return AlignTrajectory.Goal(entry=point(plan.entry), target_point=point(plan.target),
                                standoff_mm=plan.standoff_m * 1e3, name=name, law=IterativeTargeting.Goal.LAW_PAPER,
                                distance_tolerance_mm=tolerances[0], angle_tolerance_deg=tolerances[1])


def test_a_three_trajectory_plan_in_patient_drf_converges_truly_and_an_unreachable_one_fails(ros, launch):
    scene, client, processes = _start(ros, launch)
    results = client.collect(TargetingResult, contract.TARGETING_RESULT)
    ready = scene.ready_base_T_tcp
    plan = [("near", _line_near(scene, ready, se3.make_pose(se3.axis_angle_rotation([1, 0, 0], math.radians(4.0)),
                                                              [0.01, 0.0, 0.0]))),
            ("out-of-reach", _line_near(scene, ready, se3.translation_pose([0.0, 0.0, 1.5]))),
            ("tilted", _line_near(scene, ready, se3.make_pose(se3.axis_angle_rotation([0, 1, 1], math.radians(6.0)),
                                                                [-0.01, 0.015, 0.0]), standoff_mm=15.0)),
            ("deep", _line_near(scene, ready, se3.make_pose(se3.axis_angle_rotation([1, -1, 0], math.radians(3.0)),
                                                              [0.0, -0.012, -0.01]), depth_mm=80.0))]
    try:
        mixed = _align_goal(plan[0][1], "mixed-frames", LINE_TOLERANCES)
        mixed.target_point.header.frame_id = contract.LOCALIZER
        outcome = client.send_goal(AlignTrajectory, contract.ALIGN_TRAJECTORY, mixed, timeout=30.0).result
        assert outcome.status == Result.INVALID_GOAL and "one frame" in outcome.message, outcome.message
        for name, trajectory in plan:
            distance_mm, angle_deg = LINE_TOLERANCES
            sent = stamp_to_seconds(client.now())
            outcome = client.send_goal(AlignTrajectory, contract.ALIGN_TRAJECTORY,
                                       _align_goal(trajectory, name, (distance_mm, angle_deg)),
                                       timeout=90.0, server_timeout=40.0).result
            if name == "out-of-reach":
                assert outcome.status == Result.INVALID_GOAL, outcome.message
                assert "out of the robot's reach" in outcome.message, outcome.message
                continue
            assert outcome.status == Result.CONVERGED, f"{name}: {outcome.message}"
            errors = line.line_errors(scene.patient_T_tip(true_base_T_tcp(client, stamp_to_seconds(client.now()))),
                                      trajectory)
            assert errors.entry_mm < distance_mm and errors.target_mm < distance_mm, (name, errors)
            assert errors.angle_deg < angle_deg and abs(errors.depth_mm) < 2.0, (name, errors)
            # The result's claims: bounds at least the measured errors, within the tolerances.
            assert outcome.entry_error_mm <= outcome.entry_error_bound_mm < distance_mm, outcome
            assert outcome.target_error_mm <= outcome.target_error_bound_mm < distance_mm, outcome
            assert outcome.angle_error_bound_deg < angle_deg and outcome.depth_error_bound_mm < 2.0, outcome
            assert math.isfinite(outcome.roll_deg) and sent < stamp_to_seconds(client.now())
        client.wait_until(lambda: len(results) >= len(plan) + 1, 10.0, "every result on /targeting/result")
        assert [r.trajectory for r in results] == ["mixed-frames"] + [name for name, _ in plan]
        assert {r.action for r in results} == {"align_trajectory"}
    except BaseException:
        print(_logs(processes))
        raise
    for process in processes:
        assert process.returncode is None, process.log()[-2000:]
