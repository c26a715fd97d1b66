"""The default SEEG plan is valid, on the phantom, reachable and in view (offline: nominal
kinematics and the tracker model, targeting_bringup.plan_check)."""

import math

import numpy as np
import pytest

from targeting_bringup.plan_check import MIN_VIEW_MARGIN_DEG, PlanChecker, random_plan
from targeting_bringup.plan_cli import default_plan_path
from targeting_core import plan as pl
from targeting_core import se3
from tracker_sim.scene import load_scene


@pytest.fixture(scope="module")
def checker():
    return PlanChecker(load_scene())


def test_default_plan_is_the_phantom_in_patient_drf():
    plan = pl.load_plan(default_plan_path())
    scene = load_scene()
    assert plan.frame == "patient_drf" and len(plan) == 12 and len(set(plan.names)) == 12
    np.testing.assert_allclose(plan.head.center_m, scene.phantom.center, atol=1e-6)
    assert plan.head.radius_m == pytest.approx(scene.phantom.radius_m)
    for trajectory in plan.trajectories:
        assert abs(plan.head.distance_outside_m(trajectory.line.entry)) < 0.5e-3
        assert 0.03 < trajectory.line.depth_m < 0.095 and trajectory.line.standoff_m == pytest.approx(0.01)


def test_every_default_trajectory_is_reachable_and_in_view(checker):
    plan = pl.load_plan(default_plan_path())
    for check in checker.check_plan(plan):
        best = check.best
        assert best is not None, check.describe()
        assert best.view_margin_deg > 20.0 and best.joint_margin_deg > 30.0, check.describe()
        # Every approach point (30 mm outside the head on the line) is reachable too.
        line = next(t.line for t in plan.trajectories if t.name == check.name)
        approach = pl.approach_point(line, plan.head, 0.03)
        outside = pl.Trajectory(check.name, type(line)(approach + 1e-3 * line.direction, line.target, 1e-3))
        assert checker.check(outside, plan.frame).best is not None, check.name


def test_the_checker_sees_a_roll_that_loses_the_tool(checker):
    """The roll matters: for a default trajectory some rolls turn the tool's markers out of the
    visibility cone; the best one keeps them in."""
    plan = pl.load_plan(default_plan_path())
    check = checker.check(plan.trajectories[0], plan.frame)
    margins = [r.view_margin_deg for r in check.rolls]
    assert min(margins) < 0.0 < MIN_VIEW_MARGIN_DEG < max(margins)


def test_random_plans_lie_on_the_upper_half_and_pass_the_filter(checker):
    head = pl.Head(np.array([0.6, 0.0, 0.1]), 0.09)
    plan = random_plan(head, "localizer", [0.0, 0.0, 1.0], 5, np.random.default_rng(3),
                       accept=lambda t: t.line.entry[1] > 0.0)
    for trajectory in plan.trajectories:
        up = (trajectory.line.entry - head.center_m) / head.radius_m
        assert math.degrees(math.asin(up[2])) >= 30.0 and trajectory.line.entry[1] > 0.0
        assert head.distance_outside_m(trajectory.line.target) < -0.045 + 1e-9 and trajectory.line.depth_m >= 0.02
    pl.plan_from_dict(pl.plan_to_dict(plan))  # a valid plan
    with pytest.raises(ValueError, match="accepted"):
        random_plan(head, "localizer", [0.0, 0.0, 1.0], 2, np.random.default_rng(3), accept=lambda t: False,
                    max_attempts=50)
    assert se3.is_rigid(checker.base_T_frame("patient_drf"))
