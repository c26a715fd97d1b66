"""The URDF chain: forward kinematics against lwr_sim's independent model, IK to the target,
other link and joint names, chains inside larger URDFs, and refusals (no ROS)."""

import math
import re

import numpy as np
import pytest

from lwr_sim import kinematics as kin
from robot_bridge.chain import ArmChain, ChainError, IkStatus

LWR_URDF = kin.default_urdf_path().read_text()


def lbr_urdf(text: str = LWR_URDF) -> str:
    """The same arm under lbr_fri_ros2_stack's names, mounted on a world link, with a finger joint
    below the flange: the chain lbr_link_0 -> lbr_link_ee must ignore both."""
    text = re.sub(r"lwr_joint_(\d)", r"lbr_A\1", text)
    text = text.replace('"lwr_base"', '"lbr_link_0"').replace('"lwr_tcp"', '"lbr_link_ee"')
    extra = ('<link name="world"/><joint name="mount" type="fixed"><parent link="world"/>'
             '<child link="lbr_link_0"/><origin xyz="1 2 0.5" rpy="0 0 1"/></joint>'
             '<link name="finger"/><joint name="finger_joint" type="prismatic"><parent link="lbr_link_ee"/>'
             '<child link="finger"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="1" velocity="1"/>'
             '</joint></robot>')
    return text.replace("</robot>", extra)


@pytest.fixture(scope="module")
def lwr():
    return ArmChain(LWR_URDF, "lwr_base", "lwr_tcp")


def test_forward_kinematics_equals_lwr_sims_model(lwr):
    assert lwr.joint_names == kin.JOINT_NAMES
    nominal = kin.LwrKinematics.nominal()
    np.testing.assert_allclose(lwr.lower, nominal.lower)
    np.testing.assert_allclose(lwr.velocity_limits, nominal.velocity_limits)
    rng = np.random.default_rng(3)
    for q in rng.uniform(lwr.lower, lwr.upper, (20, 7)):
        np.testing.assert_allclose(lwr.forward(q), nominal.forward(q), atol=1e-12)


def test_inverse_puts_the_flange_on_workspace_targets_within_the_limits(lwr):
    for base_T_tcp in kin.sample_workspace_poses(40, seed=5):
        ik = lwr.inverse(base_T_tcp, kin.READY, limit_margin_deg=1.0)
        assert ik.success and ik.status == IkStatus.REACHED, ik.reason
        assert lwr.within_limits(ik.q, math.radians(1.0) - 1e-12)
        np.testing.assert_allclose(lwr.forward(ik.q), base_T_tcp, atol=1e-6)
        assert ik.translation_residual_mm < 1e-4


def test_lbr_names_a_world_mount_and_a_finger_change_nothing_but_names(lwr):
    lbr = ArmChain(lbr_urdf(), "lbr_link_0", "lbr_link_ee")
    assert lbr.joint_names == tuple(f"lbr_A{i}" for i in range(1, 8))
    q = kin.READY + 0.1
    np.testing.assert_allclose(lbr.forward(q), lwr.forward(q), atol=1e-12)
    target = kin.sample_workspace_poses(1, seed=8)[0]
    ik = lbr.inverse(target, kin.READY)
    assert ik.success
    np.testing.assert_allclose(lbr.forward(ik.q), target, atol=1e-6)


def test_joint_names_in_another_order_permute_the_joint_vector(lwr):
    order = [6, 0, 5, 1, 4, 2, 3]
    names = [kin.JOINT_NAMES[i] for i in order]
    chain = ArmChain(LWR_URDF, "lwr_base", "lwr_tcp", names)
    q = kin.READY + np.linspace(-0.2, 0.2, 7)
    np.testing.assert_allclose(chain.forward(q[order]), lwr.forward(q), atol=1e-12)
    np.testing.assert_allclose(chain.velocity_limits, lwr.velocity_limits[order])
    ik = chain.inverse(lwr.forward(q), kin.READY[order])
    np.testing.assert_allclose(chain.forward(ik.q), lwr.forward(q), atol=1e-6)


def test_unreachable_and_invalid_targets_say_why(lwr):
    far = kin.READY_BASE_T_TCP.copy()
    far[:3, 3] = [1.5, 0.0, 0.3]
    ik = lwr.inverse(far, kin.READY)
    assert not ik.success and ik.status == IkStatus.UNREACHABLE and "out of reach" in ik.reason
    bad = kin.READY_BASE_T_TCP.copy()
    bad[0, 0] = math.nan
    assert lwr.inverse(bad, kin.READY).status == IkStatus.INVALID
    reach = lwr.reach(far, kin.READY)
    assert not reach.reachable and math.isnan(reach.joint_margin_deg) and "out of reach" in reach.message
    reach = lwr.reach(kin.READY_BASE_T_TCP, kin.READY)
    expected = math.degrees(np.min(lwr.limit_margin(lwr.inverse(kin.READY_BASE_T_TCP, kin.READY).q)))
    assert reach.reachable and reach.message == "" and reach.joint_margin_deg == pytest.approx(expected)
    with pytest.raises(ChainError, match="q_seed must be 7 finite"):
        lwr.inverse(far, np.zeros(6))


@pytest.mark.parametrize("urdf, base, tip, names, message", [
    ("<robot", "lwr_base", "lwr_tcp", (), "does not parse"),
    (LWR_URDF, "lbr_link_0", "lwr_tcp", (), "base_link 'lbr_link_0' is not a link"),
    (LWR_URDF, "lwr_base", "", (), "tip_link '' is not a link"),
    (LWR_URDF, "lwr_tcp", "lwr_base", (), "base_link must be an ancestor of tip_link"),
    (LWR_URDF, "lwr_base", "lwr_tcp", ("lbr_A1",), "are not the joints between lwr_base and lwr_tcp"),
    (LWR_URDF, "lwr_base", "lwr_tcp", ("lwr_joint_1",) * 7, "name a joint twice"),
    (re.sub(r'velocity="[^"]*"', 'velocity="0"', LWR_URDF), "lwr_base", "lwr_tcp", (), "no velocity limit"),
])
def test_what_makes_no_chain_is_refused_with_the_reason(urdf, base, tip, names, message):
    with pytest.raises(ChainError, match=re.escape(message)):
        ArmChain(urdf, base, tip, names)
