"""The transit moves of scripts/plan keep the tip out of the head along the joint path the arm
really takes (targeting_bringup.transit, offline: the default scene and plan, lwr_sim's nominal
model; the roll of each approach: the reachable one with the largest joint margin)."""

import math

import numpy as np
import pytest

from lwr_sim.kinematics import READY, LwrKinematics
from targeting_bringup.plan_check import PlanChecker
from targeting_bringup.plan_cli import default_plan_path
from targeting_bringup.transit import IK_LIMIT_MARGIN_DEG, TRANSIT_MARGIN_MM, TransitRouter
from targeting_core import line as ln
from targeting_core import plan as pl
from targeting_core import se3
from tracker_sim.scene import load_scene

CLEARANCE_M, FINAL_APPROACH_M = 0.03, 0.01


@pytest.fixture(scope="module")
def cell():
    scene, plan, kinematics = load_scene(), pl.load_plan(default_plan_path()), LwrKinematics.nominal()
    base_T_frame = PlanChecker(scene, kinematics).base_T_frame(plan.frame)
    tcp_T_tip = scene.tcp_T_tool @ scene.tool_T_tip
    return plan, kinematics, base_T_frame, tcp_T_tip, TransitRouter(kinematics, base_T_frame, plan.head, tcp_T_tip)


def _roll(kinematics, base_T_frame, tcp_T_tip, line, q):
    margins = []
    for roll in ln.roll_candidates(24):
        reach = kinematics.reach(base_T_frame @ ln.tip_pose_on_line(line, float(roll)) @ se3.inverse(tcp_T_tip), q,
                                 limit_margin_deg=5.0)
        if reach.reachable:
            margins.append((reach.joint_margin_deg, float(roll)))
    return max(margins)[1]


def _plan_transits(cell):
    """Per trajectory of the default plan in turn (from READY): the joints before its transit
    and the transit's tip waypoints in lwr_base, as scripts/plan makes them."""
    plan, kinematics, base_T_frame, tcp_T_tip, router = cell
    q = READY.copy()
    for trajectory in plan.trajectories:
        frame_T_tip = se3.inverse(base_T_frame) @ kinematics.forward(q) @ tcp_T_tip
        roll = _roll(kinematics, base_T_frame, tcp_T_tip, trajectory.line, q)
        waypoints = pl.approach_waypoints(frame_T_tip, trajectory.line, roll, plan.head, CLEARANCE_M,
                                          FINAL_APPROACH_M)
        yield trajectory.name, q, [base_T_frame @ w for w in waypoints]
        transit = router.route(q, [base_T_frame @ w for w in waypoints])
        on_line = base_T_frame @ ln.tip_pose_on_line(trajectory.line, roll) @ se3.inverse(tcp_T_tip)
        q = kinematics.inverse(on_line, transit.q_end, limit_margin_deg=IK_LIMIT_MARGIN_DEG).q  # AlignTrajectory


def _unrouted_clearance_m(cell, q, base_T_tips):
    """The tip's nearest approach to the head moving straight in joints between the waypoints."""
    _, kinematics, _, tcp_T_tip, router = cell
    nearest = math.inf
    for base_T_tip in base_T_tips:
        q_next = kinematics.inverse(base_T_tip @ se3.inverse(tcp_T_tip), q, limit_margin_deg=IK_LIMIT_MARGIN_DEG).q
        nearest, q = min(nearest, router.tip_clearance_m(q, q_next)), q_next
    return nearest


def test_every_default_transit_keeps_the_tip_out_of_the_head(cell):
    plan, kinematics, base_T_frame, tcp_T_tip, router = cell
    crossed, split = [], []
    for name, q_start, base_T_tips in _plan_transits(cell):
        transit = router.route(q_start, base_T_tips)
        assert transit.clearance_m >= TRANSIT_MARGIN_MM * 1e-3 - 1e-6, name
        q = q_start  # the routed moves, replayed as lwr_sim drives them (IK seeded by the joints it has)
        for base_T_tip in transit.base_T_tips:
            q_next = kinematics.inverse(base_T_tip @ se3.inverse(tcp_T_tip), q, limit_margin_deg=IK_LIMIT_MARGIN_DEG).q
            assert router.tip_clearance_m(q, q_next) >= TRANSIT_MARGIN_MM * 1e-3 - 1e-6, name
            q = q_next
        np.testing.assert_allclose(q, transit.q_end)
        if _unrouted_clearance_m(cell, q_start, base_T_tips) < 0.0:
            crossed.append(name)
        if transit.added:
            split.append(name)
    # The waypoints alone are not enough: straight joint moves between them cross the head.
    assert crossed and set(crossed) <= set(split), (crossed, split)


def test_a_move_straight_through_the_head_is_refused(cell):
    plan, kinematics, base_T_frame, tcp_T_tip, router = cell
    lines = plan.trajectories
    # from above L-HIPP's entry, straight to above the opposite side: the chord goes through the head
    start = ln.tip_pose_on_line(lines[0].line, 0.0)
    start[:3, 3] = pl.approach_point(lines[0].line, plan.head, CLEARANCE_M)
    q = kinematics.inverse(base_T_frame @ start @ se3.inverse(tcp_T_tip), READY).q
    far = start.copy()
    far[:3, 3] = 2.0 * plan.head.center_m - start[:3, 3]
    with pytest.raises(pl.PlanError, match=r"transit waypoint 1: the straight move comes \d+\.\d mm inside"):
        router.route(q, [base_T_frame @ far])


def test_a_move_whose_joint_path_dips_is_split(cell):
    """A move whose straight chord is clear but whose joint path is not gets waypoints between."""
    _, kinematics, _, tcp_T_tip, router = cell
    for _name, q, base_T_tips in _plan_transits(cell):
        q_move = q
        for base_T_tip in base_T_tips:
            ik = kinematics.inverse(base_T_tip @ se3.inverse(tcp_T_tip), q_move, limit_margin_deg=IK_LIMIT_MARGIN_DEG)
            if router.tip_clearance_m(q_move, ik.q) < 0.0:
                transit = router.route(q_move, [base_T_tip])
                assert transit.added >= 1 and transit.clearance_m >= TRANSIT_MARGIN_MM * 1e-3 - 1e-6
                np.testing.assert_allclose(transit.base_T_tips[-1], base_T_tip)
                return
            q_move = ik.q
    pytest.fail("no default transit move dips into the head in joint space")
