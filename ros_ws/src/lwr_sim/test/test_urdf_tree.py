"""The link tree drawn from the URDF is the robot's model: chained, the joint transforms give
the flange pose the kinematics (Pinocchio, same file) computes; a URDF without a tree is
refused with the reason."""

import numpy as np
import pytest

from lwr_sim import urdf_tree
from lwr_sim.kinematics import JOINT_NAMES, LwrKinematics, default_urdf_path
from targeting_core import contract


def chain(tree, q):
    transforms = tree.joint_transforms(dict(zip(JOINT_NAMES, q, strict=True))) + tree.fixed_transforms()
    by_child = {child: (parent, pose) for parent, child, pose in transforms}
    pose, frame = np.eye(4), contract.LWR_TCP
    while frame != tree.root:
        parent, parent_T_frame = by_child[frame]
        pose, frame = parent_T_frame @ pose, parent
    return pose


def test_chained_links_equal_the_kinematics():
    tree = urdf_tree.load(default_urdf_path())
    kinematics = LwrKinematics.nominal()
    assert tree.root == contract.LWR_BASE
    assert [j.name for j in tree.moving] == list(JOINT_NAMES)
    assert [(j.parent, j.child) for j in tree.fixed] == [("lwr_link_7", contract.LWR_TCP)]
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(kinematics.lower, kinematics.upper)
        np.testing.assert_allclose(chain(tree, q), kinematics.forward(q), atol=1e-12)


def test_rpy_is_fixed_axis_roll_pitch_yaw():
    r = urdf_tree.rpy_matrix(0.3, -0.2, 1.1)
    c, s = np.cos, np.sin
    rz = np.array([[c(1.1), -s(1.1), 0], [s(1.1), c(1.1), 0], [0, 0, 1]])
    ry = np.array([[c(-0.2), 0, s(-0.2)], [0, 1, 0], [-s(-0.2), 0, c(-0.2)]])
    rx = np.array([[1, 0, 0], [0, c(0.3), -s(0.3)], [0, s(0.3), c(0.3)]])
    np.testing.assert_allclose(r, rz @ ry @ rx, atol=1e-12)


ROBOT = '<robot name="r"><link name="a"/><link name="b"/>{}</robot>'
JOINT = '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>{}</joint>'


@pytest.mark.parametrize(("text", "reason"), [
    ("<robot><link name='a'>", "not well-formed XML"),
    ("<robt/>", "expected <robot>"),
    (ROBOT.format(JOINT.format('<axis xyz="0 0 0"/>')), "axis is zero"),
    (ROBOT.format(JOINT.format('<origin xyz="0 nan 0"/>')), "origin xyz"),
    (ROBOT.format(JOINT.format('<origin rpy="0 0"/>')), "origin rpy"),
    (ROBOT.format(JOINT.replace("revolute", "hinge").format("")), "type 'hinge'"),
    (ROBOT.format(JOINT.replace('"b"', '"c"').format("")), "child link 'c'"),
    (ROBOT.format(""), "one root link"),
    (ROBOT.format(JOINT.format("") + JOINT.replace('"j"', '"k"').format("")), "more than one parent"),
])
def test_bad_urdf_names_the_reason(text, reason):
    with pytest.raises(urdf_tree.UrdfError, match="robot.urdf: .*" + reason.replace("(", r"\(")):
        urdf_tree.parse(text, "robot.urdf")


def test_unreadable_file(tmp_path):
    with pytest.raises(urdf_tree.UrdfError, match="cannot read"):
        urdf_tree.load(tmp_path / "missing.urdf")


@pytest.mark.graph
def test_lwr_sim_with_a_broken_urdf_fails_at_start_with_the_reason(launch, tmp_path):
    broken = tmp_path / "broken.urdf"
    broken.write_text(default_urdf_path().read_text().replace("</robot>", ""))
    process = launch("lwr_sim", "lwr_sim", params={"urdf_path": str(broken)})
    assert process.process.wait(timeout=30) == 2
    assert f"cannot start: {broken}: not well-formed XML" in process.log()
