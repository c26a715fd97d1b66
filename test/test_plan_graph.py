"""Graph test of ``scripts/plan``'s runner: lwr_sim, tracker_sim and targeting in their own
processes (fast config, tracker noise and robot error on, the scene's true calibration
published). Two trajectories of the default plan on opposite sides of the head — so the guide
retreats, goes around the head and approaches from outside — and, between them, a line the arm
cannot reach (checked offline first): the two converge with true entry, target and angle errors
within tolerance (the ground truth through the scene), the unreachable one fails with its
status and the plan goes on.
"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped

from targeting_bringup import plan_cli
from targeting_bringup.graph import default_config
from targeting_bringup.graph_runner import publish_true_calibration
from targeting_bringup.plan_check import PlanChecker
from targeting_core import contract, line, se3
from targeting_core import plan as pl
from targeting_interfaces.action import AlignTrajectory
from tracker_sim.scene import load_scene

pytestmark = pytest.mark.graph
CONFIG = ("--ros-args", "--params-file", str(default_config()))
TOLERANCES = ("--distance-tolerance-mm", "1.0", "--angle-tolerance-deg", "0.2")
"""Looser in angle than the default 0.05 deg to keep the test short (as test_align_graph)."""


def _unreachable(plan: pl.Plan, checker: PlanChecker) -> pl.Trajectory:
    """A line entering the head low on the tracker's side, where the arm cannot get the guide."""
    base_T_patient = checker.base_T_frame(plan.frame)
    patient_T_base = se3.inverse(base_T_patient)
    center = base_T_patient[:3, :3] @ plan.head.center_m + base_T_patient[:3, 3]
    elevation = math.radians(10.0)
    entry = center + plan.head.radius_m * np.array([math.cos(elevation), 0.0, math.sin(elevation)])
    to_patient = line.Line(entry, center, 0.01).transformed(patient_T_base)
    trajectory = pl.Trajectory("FAR-SIDE", to_patient)
    assert not checker.check(trajectory, plan.frame).reachable
    return trajectory


def test_plan_runner_goes_around_the_head_and_past_an_unreachable_line(ros, launch):
    scene = load_scene()
    default = pl.load_plan(plan_cli.default_plan_path())
    left, right = (next(t for t in default.trajectories if t.name == name) for name in ("L-HIPP", "R-HIPP"))
    plan = pl.Plan(default.frame, default.head, (left, _unreachable(default, PlanChecker(scene)), right))
    processes = [launch("lwr_sim", "lwr_sim", params={"time_scale": 0.02}, args=CONFIG),
                 launch("tracker_sim", "tracker_sim", args=CONFIG),
                 launch("targeting_core", "targeting", params={"robot_server_timeout": 30.0}, args=CONFIG)]
    client = ros.client
    try:
        client.latest(PoseStamped, contract.TRACKER_PATIENT_DRF_POSE, timeout=40.0)
        publish_true_calibration(client, scene, subscribers=1, timeout=40.0)
        assert client.action(AlignTrajectory, contract.ALIGN_TRAJECTORY).wait_for_server(timeout_sec=40.0)
        args = plan_cli.build_parser().parse_args(list(TOLERANCES))
        records = plan_cli.run_plan(client, plan, line.load_tool_definition(), args, scene, out=io.StringIO())
    except BaseException:
        print("\n".join(f"---- {p.log()[-3000:]}" for p in processes))
        raise
    assert [r["name"] for r in records] == ["L-HIPP", "FAR-SIDE", "R-HIPP"]
    far = records[1]
    assert far["status"] in ("ROBOT_FAILED", "INVALID_GOAL") and far["message"], far
    for record in (records[0], records[2]):
        assert record["status"] == "CONVERGED", record
        assert record["true_entry_error_mm"] < 1.0 and record["true_target_error_mm"] < 1.0, record
        assert record["true_angle_error_deg"] < 0.2, record
    assert plan_cli.truth_check(records, 1.0, 0.2).ok and plan_cli.exit_code(records) == 1
    for process in processes:
        assert process.returncode is None, process.log()[-2000:]
