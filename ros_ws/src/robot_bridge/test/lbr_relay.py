"""lwr_sim's arm published under lbr_fri_ros2_stack's names, for the bridge's graph tests.

:class:`LbrRelay` serves ``/lbr/joint_trajectory_controller/follow_joint_trajectory`` over
``lbr_A1..lbr_A7`` by forwarding every goal (joint names mapped back) to lwr_sim's
FollowJointTrajectory, its feedback, cancel and result relayed; it republishes
``/joint_states`` as ``/lbr/joint_states`` and the URDF as ``/lbr/robot_description`` with
the LBR's joint and link names (``lwr_base`` -> ``lbr_link_0``, ``lwr_link_i`` -> ``lbr_link_i``,
the flange ``lwr_tcp`` -> ``lbr_link_ee``, ``lwr_joint_i`` -> ``lbr_Ai``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree

from action_msgs.msg import GoalStatus
from control_msgs.action import FollowJointTrajectory
from rclpy.action import ActionClient, ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from lwr_sim.kinematics import JOINT_NAMES
from targeting_core import contract
from targeting_core.ros_node import topic_qos

TO_LBR = {**dict(zip(JOINT_NAMES, contract.LBR_JOINT_NAMES, strict=True)), "lwr_joint_tcp": "lbr_joint_ee",
          contract.LWR_BASE: "lbr_link_0", contract.LWR_TCP: "lbr_link_ee",
          **{f"lwr_link_{i}": f"lbr_link_{i}" for i in range(1, 8)}}
"""lwr_sim's joint and link names -> the LBR's."""
TO_LWR = {lbr: lwr for lwr, lbr in TO_LBR.items()}


def lbr_urdf(urdf_xml: str) -> str:
    """The URDF with its links and joints (and the joints' parent and child) renamed to the LBR's."""
    robot = ElementTree.fromstring(urdf_xml)
    robot.set("name", "lbr")
    for element in robot.iter():
        if element.tag in ("link", "joint") and "name" in element.attrib:
            element.set("name", TO_LBR.get(element.get("name"), element.get("name")))
        if element.tag in ("parent", "child"):
            element.set("link", TO_LBR[element.get("link")])
    return ElementTree.tostring(robot, encoding="unicode")


def _renamed(names, mapping) -> list[str]:
    return [mapping.get(n, n) for n in names]  # a name outside the map goes on as it is (refused there)


class LbrRelay:
    """The relay on ``node`` (spun by the caller's multi-threaded executor)."""

    def __init__(self, node) -> None:
        group = ReentrantCallbackGroup()
        self.goals_relayed = 0
        self.description_published = False
        self._inner = {}  # the LBR goal's id -> lwr_sim's goal handle
        self._client = ActionClient(node, FollowJointTrajectory, contract.LWR_FOLLOW_JOINT_TRAJECTORY,
                                    callback_group=group)
        self._server = ActionServer(node, FollowJointTrajectory, contract.LBR_FOLLOW_JOINT_TRAJECTORY,
                                    execute_callback=self._execute, cancel_callback=self._cancel,
                                    callback_group=group)
        self._joints = node.create_publisher(JointState, contract.LBR_JOINT_STATES, topic_qos(contract.JOINT_STATES))
        self._description = node.create_publisher(String, contract.LBR_ROBOT_DESCRIPTION,
                                                  topic_qos(contract.ROBOT_DESCRIPTION))
        node.create_subscription(JointState, contract.JOINT_STATES, self._on_joints,
                                 topic_qos(contract.JOINT_STATES), callback_group=group)
        node.create_subscription(String, contract.ROBOT_DESCRIPTION, self._on_description,
                                 topic_qos(contract.ROBOT_DESCRIPTION), callback_group=group)

    def _on_joints(self, msg: JointState) -> None:
        msg.name = _renamed(msg.name, TO_LBR)
        self._joints.publish(msg)

    def _on_description(self, msg: String) -> None:
        self._description.publish(String(data=lbr_urdf(msg.data)))
        self.description_published = True

    def _cancel(self, goal_handle) -> CancelResponse:
        inner = self._inner.get(bytes(goal_handle.goal_id.uuid))
        if inner is not None:
            inner.cancel_goal_async()  # its result (CANCELED) ends the LBR goal
        return CancelResponse.ACCEPT

    async def _execute(self, goal_handle):
        goal = goal_handle.request
        goal.trajectory.joint_names = _renamed(goal.trajectory.joint_names, TO_LWR)
        for tolerance in (*goal.path_tolerance, *goal.goal_tolerance):
            tolerance.name = TO_LWR.get(tolerance.name, tolerance.name)

        def forward(message) -> None:
            feedback = message.feedback
            feedback.joint_names = _renamed(feedback.joint_names, TO_LBR)
            goal_handle.publish_feedback(feedback)

        inner = await self._client.send_goal_async(goal, feedback_callback=forward)
        if not inner.accepted:
            goal_handle.abort()
            return FollowJointTrajectory.Result(error_code=FollowJointTrajectory.Result.INVALID_GOAL,
                                                error_string="lwr_sim rejected the goal")
        key = bytes(goal_handle.goal_id.uuid)
        self._inner[key] = inner
        self.goals_relayed += 1
        try:
            response = await inner.get_result_async()
        finally:
            del self._inner[key]
        if response.status == GoalStatus.STATUS_SUCCEEDED:
            goal_handle.succeed()
        elif response.status == GoalStatus.STATUS_CANCELED:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return response.result
