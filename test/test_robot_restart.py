"""Graph test: /targeting takes the robot back as soon as it is restarted. lwr_sim, tracker_sim
and targeting run in their own processes; lwr_sim is killed, restarted, and a goal sent 1 s
after the restart converges (it ended ROBOT_FAILED "no /joint_states for 4.8 s" while the new
robot was still starting: the silence was counted from the old robot's last message); the goal
is sent before the new robot is started, so the test does not depend on how fast it starts. And
``scripts/bringup --respawn``: the robot killed mid-goal ends the goal ROBOT_FAILED, bringup
restarts it and the next goal converges; past the restart limit bringup exits naming it."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from graph_harness import REPO_ROOT, RosHarness
from targeting_bringup.graph import default_config
from targeting_core import contract, se3
from targeting_core.ros_conversions import matrix_to_pose_msg, matrix_to_pose_stamped
from targeting_interfaces.action import IterativeTargeting
from targeting_interfaces.msg import HandEyeCalibration
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph
Result = IterativeTargeting.Result
CONFIG = ("--ros-args", "--params-file", str(default_config()))
ROBOT = {"time_scale": 0.02}
# robot_server_timeout bounds how long a goal waits for a robot that is not there: generous,
# since a node takes 3 s to start here and up to 12 s on a loaded machine. tool_pose_timeout is
# the default (2 s); the goals' tolerances are loose enough for the first 30 frames to decide.
TARGETING = {"settle_samples": 30, "tool_pose_timeout": 2.0, "robot_state_timeout": 1.0,
             "robot_server_timeout": 30.0}
TOLERANCES = {"translation_tolerance_mm": 2.0, "rotation_tolerance_deg": 0.5}


def test_a_goal_sent_while_the_robot_restarts_converges(ros, launch):
    scene = load_scene()
    robot = launch("lwr_sim", "lwr_sim", params=ROBOT, args=CONFIG)
    tracker = launch("tracker_sim", "tracker_sim", args=CONFIG)
    targeting = launch("targeting_core", "targeting", params=TARGETING, args=CONFIG)
    client = ros.client
    joints = client.collect(JointState, contract.JOINT_STATES)
    calibration = HandEyeCalibration(method="scene-truth", tcp_t_tool=matrix_to_pose_msg(scene.tcp_T_tool),
                                     drf_t_base=matrix_to_pose_msg(scene.drf_T_base))

    def goal(offset_mm, angle_deg):
        base_T_tcp = scene.ready_base_T_tcp @ se3.make_pose(
            se3.axis_angle_rotation([0.3, 1.0, 0.2], math.radians(angle_deg)), np.asarray(offset_mm) * 1e-3)
        target = scene.loc_T_base @ base_T_tcp @ scene.tcp_T_tool
        return IterativeTargeting.Goal(target=matrix_to_pose_stamped(target, contract.LOCALIZER), **TOLERANCES)

    try:
        client.latest(PoseStamped, contract.TRACKER_TOOL_POSE, timeout=40.0)
        client.publish(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, calibration, subscribers=1, timeout=40.0)
        first = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal((10, -5, 5), 3.0),
                                 timeout=60.0, server_timeout=40.0).result
        assert first.status == Result.CONVERGED, first.message

        robot.signal(signal.SIGKILL)
        robot.process.wait(10.0)
        # The scenario, not a wait: the robot stays silent for longer than robot_state_timeout +
        # tool_pose_timeout.
        time.sleep(3.0)
        # The goal is sent while no robot runs and the robot is started once it is accepted: the
        # goal must wait for it rather than count the silence before it as a failure.
        outcome: dict = {}
        accepted = threading.Event()
        sender = threading.Thread(target=lambda: outcome.update(result=client.send_goal(
            IterativeTargeting, contract.ITERATIVE_TARGETING, goal((-5, 10, 0), 2.0), timeout=90.0,
            on_accepted=lambda _handle: accepted.set()).result))
        sent = time.monotonic()
        sender.start()
        assert accepted.wait(30.0), "the goal sent while the robot was down was not accepted"
        count = len(joints)
        restarted = launch("lwr_sim", "lwr_sim", params=ROBOT, args=CONFIG)
        sender.join(100.0)
        assert "result" in outcome, "the goal sent before the restart got no result"
        assert outcome["result"].status == Result.CONVERGED, outcome["result"].message
        assert time.monotonic() - sent < 60.0
        # This client discovers the new robot on its own schedule, maybe after /targeting did.
        client.wait_until(lambda: len(joints) > count, 20.0, "joint states of the restarted robot")
    except BaseException:
        print("---- targeting log ----\n" + targeting.log()[-4000:])
        raise
    for process in (restarted, tracker, targeting):
        assert process.returncode is None, process.log()[-2000:]


def _bringup_pids(log_path, name: str) -> list[int]:
    """The pids scripts/bringup reported for ``name``, in order of start."""
    text = log_path.read_text(errors="replace") if log_path.exists() else ""
    return [int(line.rsplit("pid ", 1)[1].rstrip(")")) for line in text.splitlines()
            if line.startswith(f"[bringup] started {name} (pid ")]


def test_bringup_respawn_restarts_the_robot_and_targeting_takes_it_back(ros_domain, tmp_path):
    """scripts/bringup --respawn 1: lwr_sim is SIGKILLed in the middle of a goal, which ends
    ROBOT_FAILED; bringup restarts it with a log line, the next goal converges on the new robot;
    killed a second time (past the limit) bringup exits 1 naming it."""
    scene = load_scene()
    out = tmp_path / "bringup.out"
    # time_scale 0.3: a correction takes about a second, long enough to kill the robot mid-motion.
    command = [str(REPO_ROOT / "scripts" / "bringup"), "--respawn", "1", "--nodes", "lwr_sim,tracker_sim,targeting",
               "--run-dir", str(tmp_path / "run"), "--config", str(_fast_config(tmp_path, time_scale=0.3))]
    with open(out, "w") as sink:
        bringup = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT, start_new_session=True)
    calibration = HandEyeCalibration(method="scene-truth", tcp_t_tool=matrix_to_pose_msg(scene.tcp_T_tool),
                                     drf_t_base=matrix_to_pose_msg(scene.drf_T_base))
    goal = IterativeTargeting.Goal(
        target=matrix_to_pose_stamped(scene.loc_T_base @ scene.ready_base_T_tcp @ se3.make_pose(
            se3.axis_angle_rotation([0.3, 1.0, 0.2], math.radians(3.0)), [0.02, -0.01, 0.01]) @ scene.tcp_T_tool,
            contract.LOCALIZER), **TOLERANCES)
    try:
        with RosHarness(ros_domain) as harness:
            client = harness.client
            client.wait_until(lambda: "graph is up" in out.read_text(), timeout=120.0, what="the graph")
            client.publish(HandEyeCalibration, contract.CALIBRATION_HAND_EYE, calibration, subscribers=1,
                           timeout=30.0)
            moving = threading.Event()
            outcome = {}

            def run():
                outcome["first"] = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal,
                                                    timeout=60.0, on_feedback=lambda _f: moving.set())

            runner = threading.Thread(target=run, daemon=True)
            runner.start()
            assert moving.wait(30.0), "no feedback: the goal did not start moving"
            joints = client.collect(JointState, contract.JOINT_STATES)
            client.wait_until(lambda: joints and any(v != 0.0 for v in joints[-1].velocity), timeout=30.0,
                              what="the robot moving: inside the first correction")
            os.kill(_bringup_pids(out, "lwr_sim")[-1], signal.SIGKILL)
            runner.join(30.0)
            first = outcome["first"].result
            assert first.status == Result.ROBOT_FAILED, (first.status, first.message)
            assert "robot" in first.message
            client.wait_until(lambda: len(_bringup_pids(out, "lwr_sim")) == 2, timeout=30.0, what="the restart")
            assert "lwr_sim exited with code" in out.read_text() and "restart 1 of 1" in out.read_text()
            second = client.send_goal(IterativeTargeting, contract.ITERATIVE_TARGETING, goal, timeout=90.0).result
            assert second.status == Result.CONVERGED, second.message

            os.kill(_bringup_pids(out, "lwr_sim")[-1], signal.SIGKILL)
            assert bringup.wait(30.0) == 1
            assert "node lwr_sim exited" in out.read_text() and "the limit (--respawn 1)" in out.read_text()
    except BaseException:
        print("---- bringup ----\n" + out.read_text()[-4000:])
        raise
    finally:
        if bringup.poll() is None:
            os.killpg(bringup.pid, signal.SIGINT)
            bringup.wait(30.0)


def _fast_config(tmp_path, time_scale: float):
    """The default parameter file with the test's robot speed and targeting timeouts."""
    import yaml

    config = yaml.safe_load(default_config().read_text())
    config.setdefault("lwr_sim", {}).setdefault("ros__parameters", {})["time_scale"] = time_scale
    config.setdefault("targeting", {}).setdefault("ros__parameters", {}).update(TARGETING)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    return path
