"""Flange motions of the /calibration node's auto_calibrate through the robot's MoveToPose
action: the ``move`` of :func:`calibration.procedure.auto_calibrate`."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from calibration.procedure import Canceled, MotionFailed
from calibration.ros_streams import CANCEL_CHECK_S
from targeting_core import contract
from targeting_core.ros_actions import SafeActionClient
from targeting_core.ros_conversions import matrix_to_pose_stamped
from targeting_interfaces.action import MoveToPose

ROBOT_SERVER_TIMEOUT_S = 5.0
ROBOT_GOAL_TIMEOUT_S = 10.0


class RobotMotion:
    """MoveToPose goals sent by ``node``: ``duration_scale`` goes with each one (0: the robot's
    own time_scale), and a motion not done within ``motion_timeout`` [s] is canceled."""

    def __init__(self, node, duration_scale: float, motion_timeout: float, callback_group=None) -> None:
        self._clock = node.get_clock()
        self.duration_scale, self.motion_timeout = duration_scale, motion_timeout
        self._client = SafeActionClient(node, MoveToPose, contract.MOVE_TO_POSE, callback_group=callback_group)

    def _wait_future(self, future, timeout: float, should_cancel: Callable[[], bool]):
        """The result of a robot-client future, None after ``timeout`` s; raises Canceled."""
        deadline = time.monotonic() + timeout
        while not self._client.wait(future, min(max(0.0, deadline - time.monotonic()), CANCEL_CHECK_S)):
            if should_cancel():
                raise Canceled()
            if time.monotonic() > deadline:
                return None
        return future.result()

    def move(self, base_T_tcp: np.ndarray, should_cancel: Callable[[], bool]) -> None:
        """Move the flange through MoveToPose; MotionFailed says why it did not get there."""
        if not self._client.wait_for_server(timeout_sec=ROBOT_SERVER_TIMEOUT_S):
            raise MotionFailed(f"{contract.MOVE_TO_POSE} is not available")
        goal = MoveToPose.Goal(
            target=matrix_to_pose_stamped(base_T_tcp, contract.LWR_BASE, self._clock.now().to_msg()),
            duration_scale=float(self.duration_scale))
        handle = self._wait_future(self._client.send_goal_async(goal), ROBOT_GOAL_TIMEOUT_S, should_cancel)
        if handle is None or not handle.accepted:
            raise MotionFailed("the robot did not accept the motion")
        try:
            wrapped = self._wait_future(handle.get_result_async(), self.motion_timeout, should_cancel)
        except Canceled:
            handle.cancel_goal_async()
            raise
        if wrapped is None:
            handle.cancel_goal_async()
            raise MotionFailed(f"the motion did not finish within {self.motion_timeout:g} s")
        result = wrapped.result
        if result.status != MoveToPose.Result.REACHED:
            raise MotionFailed(f"robot refused or failed (status {result.status}): {result.message}")
