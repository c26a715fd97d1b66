"""A bag's plan (targeting_bag.plan_view): AlignTrajectory goals grouped by trajectory, the
achieved axes in the plan's frame, the table and the drawing; fed messages as the bag has them."""

import math
from types import SimpleNamespace as NS

import numpy as np

from targeting_bag.plan_view import PLAN_COLUMNS, PlanCollector, plan_rows, plot_plan
from targeting_core import contract, se3
from targeting_core.line import Line, tip_pose_on_line

CONVERGED = contract.Status.CONVERGED.name


def _header(stamp, frame="localizer"):
    return NS(stamp=NS(sec=int(stamp), nanosec=int(round((stamp % 1) * 1e9))), frame_id=frame)


def _pose_msg(a_T_b, stamp):
    xyz, q = se3.xyz_quat_from_pose(a_T_b)
    return NS(header=_header(stamp), pose=NS(position=NS(x=xyz[0], y=xyz[1], z=xyz[2]),
                                             orientation=NS(x=q[0], y=q[1], z=q[2], w=q[3])))


def _point(xyz, frame):
    return NS(header=_header(0.0, frame), point=NS(x=xyz[0], y=xyz[1], z=xyz[2]))


def _result(goal_id, name, line, status=CONVERGED, action="align_trajectory", frame="patient_drf"):
    return NS(goal_id=goal_id, trajectory=name, action=action, status_name=status, entry=_point(line.entry, frame),
              target_point=_point(line.target, frame), entry_error_mm=0.1, target_error_mm=0.2, angle_error_deg=0.01,
              depth_error_mm=-0.3, entry_error_bound_mm=0.2, target_error_bound_mm=0.3, angle_error_bound_deg=0.04,
              roll_deg=12.0)


def test_goals_grouped_by_trajectory_with_the_achieved_axis_in_the_plan_frame(tmp_path):
    loc_T_patient = se3.make_pose(se3.axis_angle_rotation([0.3, 1, 0.2], 2.0), [0.1, 0.3, 1.9])
    tool_T_tip = se3.make_pose(se3.axis_angle_rotation([1, 0, 0], 0.7), [0.0, -0.08, -0.12])
    left = Line([0.08, 0.02, 0.03], [0.03, 0.0, 0.0], 0.01)
    right = Line([-0.08, 0.02, 0.03], [-0.03, 0.0, 0.0], 0.01)
    collector = PlanCollector()
    collector.add_reference(contract.TRACKER_PATIENT_DRF_POSE, _pose_msg(loc_T_patient, 9.0))
    for goal_id, line, stamp in (("g1", left, 10.0), ("g2", right, 20.0), ("g3", right, 30.0)):
        patient_T_tip = se3.translation_pose([0.0005, 0.0, 0.0]) @ tip_pose_on_line(line, 0.4)
        loc_T_tool = loc_T_patient @ patient_T_tip @ se3.inverse(tool_T_tip)
        collector.add_iteration(NS(action="align_trajectory", goal_id=goal_id, header=_header(stamp),
                                   measured_tool_pose=_pose_msg(loc_T_tool, stamp)))
    collector.add_result(_result("g1", "L-HIPP", left))
    collector.add_result(_result("g2", "R-HIPP", right, status="TOOL_NOT_VISIBLE"))
    collector.add_result(_result("g3", "R-HIPP", right))
    collector.add_result(_result("g0", "", left, action="iterative_targeting"))
    view = collector.view(tool_T_tip, (np.zeros(3), 0.09))
    assert view.frame == "patient_drf" and [t.name for t in view.trajectories] == ["L-HIPP", "R-HIPP"]
    first, second = view.trajectories
    assert (second.status, second.attempts, second.goal_id) == (CONVERGED, 2, "g3") and first.attempts == 1
    np.testing.assert_allclose(first.axis, left.direction, atol=1e-9)
    np.testing.assert_allclose(first.tip_m, left.tip_position + [0.0005, 0.0, 0.0], atol=1e-9)
    assert view.head_radius_m == 0.09 and view.note == ""
    rows = plan_rows(view)
    assert len(rows[0]) == len(PLAN_COLUMNS) and rows[1][:3] == ["R-HIPP", CONVERGED, "2"]
    assert plot_plan(view, tmp_path / "plan.png").stat().st_size > 10_000


def test_without_a_reference_pose_there_is_no_axis_and_no_plan_without_align_goals():
    collector = PlanCollector()
    assert collector.view(np.eye(4)) is None
    line = Line([0.0, 0.0, 0.1], [0.0, 0.0, 0.05], 0.0)
    collector.add_iteration(NS(action="align_trajectory", goal_id="g1", header=_header(1.0),
                               measured_tool_pose=_pose_msg(np.eye(4), 1.0)))
    collector.add_result(_result("g1", "A", line))
    view = collector.view(np.eye(4), (np.zeros(3), 0.09))
    assert view.trajectories[0].axis is None and "without a measured tip pose" in view.note
    assert math.isclose(view.head_radius_m, 0.09)
    localizer = PlanCollector()
    localizer.add_iteration(NS(action="align_trajectory", goal_id="g1", header=_header(1.0),
                               measured_tool_pose=_pose_msg(np.eye(4), 1.0)))
    localizer.add_result(_result("g1", "A", line, frame="localizer"))
    view = localizer.view(np.eye(4), (np.zeros(3), 0.09))
    assert view.trajectories[0].axis == [0.0, 0.0, 1.0] and view.head_radius_m is None


def test_a_tool_pose_in_the_goal_frame_is_used_as_it_is():
    """The targeting node publishes an AlignTrajectory goal's measured tool pose in the goal's frame."""
    tool_T_tip = se3.translation_pose([0.0, 0.0, 0.1])
    plan_line = Line([0.0, 0.0, 0.1], [0.0, 0.0, 0.05], 0.01)
    patient_T_tool = tip_pose_on_line(plan_line, 0.3) @ se3.inverse(tool_T_tip)
    measured = _pose_msg(patient_T_tool, 1.0)
    measured.header.frame_id = "patient_drf"
    collector = PlanCollector()
    collector.add_iteration(NS(action="align_trajectory", goal_id="g1", header=_header(1.0),
                               measured_tool_pose=measured))
    collector.add_result(_result("g1", "A", plan_line))
    view = collector.view(tool_T_tip)
    np.testing.assert_allclose(view.trajectories[0].tip_m, plan_line.tip_position, atol=1e-12)
    np.testing.assert_allclose(view.trajectories[0].axis, plan_line.direction, atol=1e-12)
