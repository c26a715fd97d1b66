"""The transform tree read back from bags (tf_tree), the 3-D view of the cell (cell_view) and
what replay keeps of latched topics: ROS-free, on synthetic bags with a known truth."""

import numpy as np
import pytest

from targeting_bag import analysis, bagfile, playback, synthetic
from targeting_bag.tf_tree import TfError, TfTree
from targeting_core import contract, se3


def pose(rotvec, xyz):
    return se3.make_pose(se3.so3_exp(np.asarray(rotvec, dtype=float)), np.asarray(xyz, dtype=float))


def test_tree_chains_static_and_moving_edges_at_a_time():
    tree = TfTree()
    a_T_b, b_T_c0, b_T_c1 = pose([0.1, 0.2, 0.3], [1, 2, 3]), pose([0, 0, 0.5], [0, 1, 0]), pose([0.4, 0, 0], [0, 0, 1])
    tree.add("a", "b", 0.0, a_T_b, static=True)
    tree.add("b", "c", 2.0, b_T_c1, static=False)
    tree.add("b", "c", 1.0, b_T_c0, static=False)  # out of order: kept sorted
    np.testing.assert_allclose(tree.pose("a", "c", 1.5), a_T_b @ b_T_c0)
    np.testing.assert_allclose(tree.pose("a", "c"), a_T_b @ b_T_c1)
    assert tree.path("a", "c") == ["a", "b", "c"]
    with pytest.raises(TfError, match="at or before"):
        tree.pose("a", "c", 0.5)
    with pytest.raises(TfError, match="last seen"):
        tree.pose("a", "c", 10.0, max_age_s=1.0)
    with pytest.raises(TfError, match="no transform to frame 'd'"):
        tree.pose("a", "d")
    tree.add("c", "a2", 0.0, np.eye(4), static=True)
    tree.add("a2", "c", 3.0, np.eye(4), static=False)  # c re-parented: a loop
    with pytest.raises(TfError, match="loop"):
        tree.pose("a", "c")


def test_min_interval_thins_moving_samples():
    tree = TfTree(min_interval_s=0.25)
    for i in range(64):  # binary fractions: exact stamps
        tree.add("a", "b", i * 0.0625, np.eye(4), static=False)
    stamps, poses = tree.samples("b")
    assert poses.shape == (16, 4, 4)
    np.testing.assert_array_equal(stamps, np.arange(16) * 0.25)


def test_a_bag_without_tf_still_analyses_with_a_note(tmp_path):
    messages, truths, _ = synthetic.simulate_run([synthetic.GoalSpec(0.0)])
    synthetic.write_bag(tmp_path / "bag", messages)
    result = analysis.analyse_bag(tmp_path / "bag")
    assert result.cell is None and "no /tf" in result.cell_note
    assert len(result.goals) == 1 and result.goals[0].status == truths[0].status
    assert "3-D view of the cell: no /tf" in analysis.summary_table(result)


def test_the_view_places_the_frames_of_the_bag(tmp_path):
    messages, _, truth = synthetic.simulate_run([synthetic.GoalSpec(0.0), synthetic.GoalSpec(20.0)], transforms=True)
    synthetic.write_bag(tmp_path / "bag", messages)
    result = analysis.analyse_bag(tmp_path / "bag")
    view = result.cell
    assert view is not None and result.cell_note == ""
    np.testing.assert_allclose(np.array(view.frames_mm[contract.BASE_DRF])[:3, 3], truth.loc_T_drf[:3, 3] * 1e3)
    iterations = [m for topic, _, m in messages if topic == contract.TARGETING_ITERATION]
    last = iterations[-1]
    loc_T_tool = se3.pose_from_xyz_quat(
        [getattr(last.measured_tool_pose.pose.position, a) for a in "xyz"],
        [getattr(last.measured_tool_pose.pose.orientation, a) for a in "xyzw"])
    np.testing.assert_allclose(view.tool_path_mm[-1], loc_T_tool[:3, 3] * 1e3, atol=1e-6)
    assert len(view.tool_path_mm) == len(iterations)
    # The reported flange through Y_hat and X_hat: tool_model where the robot believes the tool is.
    base_T_tcp = se3.pose_from_xyz_quat(
        [getattr(last.reported_tcp_pose.pose.position, a) for a in "xyz"],
        [getattr(last.reported_tcp_pose.pose.orientation, a) for a in "xyzw"])
    model = truth.loc_T_drf @ truth.drf_T_base @ base_T_tcp @ truth.tcp_T_tool
    np.testing.assert_allclose(np.array(view.frames_mm[contract.TOOL_MODEL])[:3, 3], model[:3, 3] * 1e3, atol=1e-6)
    assert len(view.targets_mm) == 1  # both goals aim at the same target
    assert view.robot_last_mm and len(view.robot_last_mm) == 2  # lwr_base -> lwr_tcp: no links here
    assert "cell" in analysis.to_dict(result)


def test_replay_keeps_every_latched_message_of_a_topic(tmp_path):
    messages, _, _ = synthetic.simulate_run([synthetic.GoalSpec(0.0)], transforms=True)
    ts = bagfile.make_typestore()
    more = synthetic.tf_message(ts, 0.6, [(contract.LWR_BASE, "lwr_link_1", np.eye(4))])
    synthetic.write_bag(tmp_path / "bag", [*messages, (contract.TF_STATIC, 0.6, more)])
    with bagfile.open_bag(tmp_path / "bag") as bag:
        plans = {plan.name: plan for plan in playback.topic_plans(bag)}
    assert plans[contract.TF_STATIC].transient_local and plans[contract.TF_STATIC].depth == 2
    assert plans[contract.TF].depth == 10 and not plans[contract.TF].transient_local
