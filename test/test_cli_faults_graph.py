"""The user's scripts under faults, on a live graph: Ctrl-C on ``scripts/target`` and
``scripts/plan`` cancels the running goal, waits for its end and leaves the arm still within 1 s;
``scripts/target`` notices a /targeting that died mid-goal and exits with the reason. None of them
prints a traceback or "exception never retrieved"."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from graph_harness import REPO_ROOT, LiveGraph, default_sigint, wait_until
from targeting_core import contract, se3
from targeting_core.ros_conversions import stamp_to_seconds
from targeting_interfaces.msg import TargetingIteration, TargetingResult

pytestmark = pytest.mark.graph

REAL_TIME = {"lwr_sim": {"time_scale": 1.0}, "targeting": {"tool_pose_timeout": 5.0}}
"""Motions at real speed (>= 3 s each): Ctrl-C lands in the middle of one."""
STILL_WITHIN_S = 1.0
NOISE = ("Traceback", "never retrieved", "Destroyable")


@pytest.fixture
def graph(tmp_path):
    with LiveGraph(tmp_path / "run", nodes=("lwr_sim", "tracker_sim", "targeting"), extra_params=REAL_TIME) as live:
        live.publish_true_calibration()
        yield live


def _script(name: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([str(REPO_ROOT / "scripts" / name), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ), start_new_session=True,
                            preexec_fn=default_sigint)


def _target_args(graph) -> list[str]:
    loc_T_target = graph.target_near((25.0, -20.0, 15.0), 6.0)
    xyz_mm = loc_T_target[:3, 3] * 1e3
    _, quat = se3.xyz_quat_from_pose(loc_T_target)
    return [*(f"{v:.3f}" for v in xyz_mm), "--quat", *(f"{v:.9f}" for v in quat)]


def _moving(graph) -> bool:
    msg = graph.client.latest(JointState, contract.JOINT_STATES, timeout=10.0)
    return bool(len(msg.velocity)) and float(np.max(np.abs(msg.velocity))) > 1e-3


def _still_after(graph, t_s: float) -> float:
    """The arm's largest joint speed in the first joint state stamped after ``t_s`` [rad/s]."""
    msg = wait_until(lambda: (m := graph.client.latest(JointState, contract.JOINT_STATES))
                     and stamp_to_seconds(m.header.stamp) > t_s and m, 10.0, "a joint state after the interrupt")
    return float(np.max(np.abs(msg.velocity)))


def _interrupt_and_check(proc: subprocess.Popen, graph, results: list) -> None:
    """Ctrl-C the script: it exits 130 saying its goal ended CANCELED, prints no traceback, the
    arm is still 1 s later and the goal's recorded result is CANCELED."""
    sent_at = stamp_to_seconds(graph.client.now())
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=30.0)
    assert proc.returncode == 130, err
    assert "interrupted: goal canceled, it ended CANCELED" in err
    assert not any(word in err for word in NOISE), err
    assert _still_after(graph, sent_at + STILL_WITHIN_S) < 1e-3
    wait_until(lambda: results, 10.0, "the goal's result")


def test_ctrl_c_on_target_cancels_the_goal_and_the_arm_stops(graph):
    results = graph.client.collect(TargetingResult, contract.TARGETING_RESULT)
    proc = _script("target", *_target_args(graph))
    wait_until(lambda: _moving(graph), 90.0, "the arm moving for the goal")
    _interrupt_and_check(proc, graph, results)
    assert results[-1].status == contract.Status.CANCELED


def test_ctrl_c_on_plan_cancels_the_alignment(graph):
    iterations = graph.client.collect(TargetingIteration, contract.TARGETING_ITERATION)
    results = graph.client.collect(TargetingResult, contract.TARGETING_RESULT)
    proc = _script("plan", "--only", "L-HIPP")
    wait_until(lambda: iterations, 120.0, "the alignment's first iteration")
    _interrupt_and_check(proc, graph, results)
    assert [r.status_name for r in results] == ["CANCELED"], "the alignment must not go on after Ctrl-C"


def test_target_exits_with_the_reason_when_targeting_dies_mid_goal(graph):
    proc = _script("target", *_target_args(graph))
    wait_until(lambda: _moving(graph), 90.0, "the arm moving for the goal")
    graph.graph.processes["targeting"].send_signal(signal.SIGKILL)
    killed = time.monotonic()
    _, err = proc.communicate(timeout=180.0)
    assert proc.returncode == 2, err
    assert "the action server left the graph during the goal" in err
    assert not any(word in err for word in NOISE), err
    print(f"scripts/target noticed the dead server after {time.monotonic() - killed:.1f} s")
