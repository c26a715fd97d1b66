"""/targeting's one link to the robot: its state (joint speeds, the flange pose it reports),
waits for it to be alive and still, the claim on the arm for a goal, the reach check and one
motion at a time, each failure a :class:`~targeting_core.loop.TargetingAborted` with the goal's
status.

The robot is ``/lwr/move_to_pose`` (MoveToPose), ``/lwr/check_reach`` (CheckReach),
``/lwr/claim_arm`` (ClaimArm), ``/joint_states`` and ``/lwr/tcp_pose`` (``docs/design.md`` §4).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable

import numpy as np
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from targeting_core import contract, se3
from targeting_core.contract import LWR_BASE, Status
from targeting_core.loop import TargetingAborted
from targeting_core.ros_actions import SafeActionClient
from targeting_core.ros_conversions import (
    matrix_to_pose_msg,
    matrix_to_pose_stamped,
    pose_stamped_to_matrix,
    stamp_to_seconds,
)
from targeting_core.safety import GoalEnvelope
from targeting_interfaces.action import MoveToPose
from targeting_interfaces.srv import CheckReach, ClaimArm

Check = Callable[[], None]
"""Called while the link waits; raises to end the wait (a goal's cancel)."""
CANCEL_WAIT_S = 2.0
"""How long a cancel of a motion waits for the robot to answer."""
HALT_WAIT_S = 3.0
"""How long a goal that stopped a motion waits for the arm to be still before it ends."""
CLAIM_WAIT_S = 5.0
"""How long a claim on the arm, or its release, waits for the robot to answer."""
RENEWALS_PER_LEASE = 3
"""A held claim is renewed this many times per lease: two renewals may go astray."""


@dataclasses.dataclass(frozen=True)
class RobotLimits:
    """The waits of the robot link, from /targeting's parameters (their descriptions there)."""

    still_velocity: float
    settle_time: float
    tool_pose_timeout: float
    motion_timeout: float
    robot_state_timeout: float
    robot_server_timeout: float


class RobotLink:
    """The robot as one goal at a time sees it (``node``'s clients; ``limits()`` read per call)."""

    def __init__(self, node, limits: Callable[[], RobotLimits], callback_group=None) -> None:
        self._node = node
        self._limits = limits
        self._cond = threading.Condition()
        self._base_T_tcp: tuple[float, np.ndarray] | None = None
        self._joint_speed = math.inf
        self._joint_stamp = 0.0
        self._joint_received = time.monotonic()  # silence counts from the start
        self._callback_group = callback_group
        self._owner = node.get_fully_qualified_name()
        self._move = SafeActionClient(node, MoveToPose, contract.MOVE_TO_POSE, callback_group=callback_group)
        self._reach = node.create_client(CheckReach, contract.CHECK_REACH, callback_group=callback_group)
        self._claim = node.create_client(ClaimArm, contract.LWR_CLAIM_ARM, callback_group=callback_group)

    # ------------------------------------------------------------------ state

    def on_tcp_pose(self, msg: PoseStamped) -> None:
        try:
            base_T_tcp = pose_stamped_to_matrix(msg, LWR_BASE, "tcp pose")
        except se3.PoseError as exc:
            self._node.get_logger().warn(f"ignoring robot pose: {exc}", throttle_duration_sec=5.0)
            return
        with self._cond:
            self._base_T_tcp = (stamp_to_seconds(msg.header.stamp), base_T_tcp)
            self._cond.notify_all()

    def on_joint_state(self, msg: JointState) -> None:
        with self._cond:
            self._joint_speed = float(np.max(np.abs(msg.velocity))) if len(msg.velocity) else 0.0
            self._joint_stamp = stamp_to_seconds(msg.header.stamp)
            self._joint_received = time.monotonic()
            self._cond.notify_all()

    def base_T_tcp(self) -> np.ndarray | None:
        """The flange pose the robot reported last, or None before the first."""
        with self._cond:
            return self._base_T_tcp[1] if self._base_T_tcp is not None else None

    def check_alive(self) -> None:
        """ROBOT_FAILED when no joint state came for ``robot_state_timeout``."""
        with self._cond:
            silent = time.monotonic() - self._joint_received
        if silent > self._limits().robot_state_timeout:
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot silent: no {contract.JOINT_STATES} for {silent:.1f} s "
                                   "(is /lwr_sim running?)")

    def wait_alive(self, check: Check) -> None:
        """A goal that starts while the robot is silent (restarting, say) or before its first
        state reached this node (just started) waits up to ``robot_server_timeout`` for its joint
        states and flange pose: the silence before the goal is not the robot's failure."""
        limits = self._limits()
        deadline = time.monotonic() + limits.robot_server_timeout

        def silent() -> bool:
            return time.monotonic() - self._joint_received > limits.robot_state_timeout or self._base_T_tcp is None

        with self._cond:
            if silent():
                self._node.get_logger().info(
                    f"robot silent for {time.monotonic() - self._joint_received:.1f} s: waiting up to "
                    f"{limits.robot_server_timeout:g} s for {contract.JOINT_STATES}")
            while silent():
                check()
                if time.monotonic() > deadline:
                    self.check_alive()
                self._cond.wait(timeout=0.05)

    def wait_still(self, after: float, check: Check) -> tuple[float, np.ndarray]:
        """Wait until the robot is still and its reported state is newer than ``after`` (the end
        of the last motion, node clock [s]); returns the time frames count as fresh from (plus
        ``settle_time``) and the flange pose reported then."""
        limits = self._limits()
        timeout = limits.tool_pose_timeout + limits.settle_time
        deadline = time.monotonic() + timeout
        with self._cond:
            while not (self._joint_speed <= limits.still_velocity and self._joint_stamp >= after
                       and self._base_T_tcp is not None and self._base_T_tcp[0] >= after):
                check()
                if time.monotonic() - self._joint_received > 1.0 + limits.tool_pose_timeout:
                    self.check_alive()
                if time.monotonic() > deadline:
                    raise TargetingAborted(Status.ROBOT_FAILED, "robot state not received or robot not still "
                                           f"within {timeout:.1f} s (is /lwr_sim running?)")
                self._cond.wait(timeout=0.05)
            return max(after, self._base_T_tcp[0]) + limits.settle_time, self._base_T_tcp[1]

    # ------------------------------------------------------------------ the claim on the arm

    def claim(self) -> ArmClaim:
        """Claim the arm for a goal (:data:`contract.LWR_CLAIM_ARM`): until the returned claim is
        released (it is a context manager) the robot refuses every other client's motion; it is
        renewed meanwhile, and lapses by itself if this node dies. ROBOT_FAILED when the robot
        does not answer or another owner holds the arm (say, an automatic calibration)."""
        if not self._claim.wait_for_service(timeout_sec=self._limits().robot_server_timeout):
            raise TargetingAborted(Status.ROBOT_FAILED,
                                   f"robot claim service {contract.LWR_CLAIM_ARM} is not available")
        answer = self._call_claim(release=False)
        if answer is None:
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot claim {contract.LWR_CLAIM_ARM}: no answer within "
                                   f"{CLAIM_WAIT_S:g} s")
        if not answer.granted:
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot: {answer.message}")
        period = max(0.05, answer.lease_s / RENEWALS_PER_LEASE)
        renewal = self._node.create_timer(period, self._renew, callback_group=self._callback_group)
        return ArmClaim(lambda: self._release(renewal))

    def _call_claim(self, release: bool) -> ClaimArm.Response | None:
        """One claim or release request; its answer, or None after :data:`CLAIM_WAIT_S`."""
        done = threading.Event()
        future = self._claim.call_async(ClaimArm.Request(owner=self._owner, release=release))
        future.add_done_callback(lambda _future: done.set())
        return future.result() if done.wait(CLAIM_WAIT_S) else None

    def _renew(self) -> None:
        """Renew the claim (a timer); a refusal is logged: the next motion then ends BUSY."""
        def answered(future) -> None:
            answer = future.result()
            if answer is not None and not answer.granted:
                self._node.get_logger().error(f"the claim on the arm was lost: {answer.message}")

        self._claim.call_async(ClaimArm.Request(owner=self._owner)).add_done_callback(answered)

    def _release(self, timer) -> None:
        """Stop renewing and give the claim up; a release that goes unanswered is logged (the
        claim then lapses with its lease)."""
        self._node.destroy_timer(timer)
        answer = self._call_claim(release=True)
        if answer is None or not answer.granted:
            why = "no answer" if answer is None else answer.message
            self._node.get_logger().warn(f"releasing the arm: {why}; the claim lapses with its lease")

    # ------------------------------------------------------------------ reach and motion

    def check_reach(self, base_T_tcps: np.ndarray) -> CheckReach.Response:
        """:data:`contract.CHECK_REACH` for flange poses (n, 4, 4); ROBOT_FAILED when it does not answer."""
        wait = self._limits().robot_server_timeout
        if not self._reach.wait_for_service(timeout_sec=wait):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot reach check {contract.CHECK_REACH} is not available")
        done = threading.Event()
        future = self._reach.call_async(CheckReach.Request(poses=[matrix_to_pose_msg(p) for p in base_T_tcps]))
        future.add_done_callback(lambda _future: done.set())
        answer = future.result() if done.wait(wait + 5.0) else None
        if answer is None or len(answer.reachable) != len(base_T_tcps):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot reach check {contract.CHECK_REACH}: no answer")
        return answer

    def move(self, base_T_tcp_next: np.ndarray, cancelled: Callable[[], bool],
             envelope: GoalEnvelope | None = None) -> float:
        """Command one motion and wait for it; returns the motion time the robot reported. With an
        ``envelope`` a command outside it is never sent and a motion whose reported flange pose
        leaves it is stopped: DIVERGED. ``cancelled()`` true stops the motion: CANCELED."""
        if envelope is not None and (problem := envelope.flange_problem(base_T_tcp_next)):
            raise TargetingAborted(Status.DIVERGED, f"{problem}; the robot holds its pose")
        limits = self._limits()
        if not self._move.wait_for_server(timeout_sec=limits.robot_server_timeout):
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot action server {contract.MOVE_TO_POSE} is not available")
        goal = MoveToPose.Goal(target=matrix_to_pose_stamped(base_T_tcp_next, LWR_BASE,
                                                             self._node.get_clock().now().to_msg()),
                               owner=self._owner)
        sent = self._move.send_goal_async(goal)

        def cancel_sent():  # a cancel before the robot answered: stop the motion it may still accept
            if self._move.wait(sent, CANCEL_WAIT_S) and sent.result().accepted:
                self._move.wait(sent.result().cancel_goal_async(), CANCEL_WAIT_S)

        robot_handle = self._wait(sent, limits.motion_timeout, "robot goal", cancelled, cancel_sent)
        if not robot_handle.accepted:
            raise TargetingAborted(Status.ROBOT_FAILED, "the robot rejected the motion goal")

        def cancel_robot():
            self._move.wait(robot_handle.cancel_goal_async(), CANCEL_WAIT_S)

        def watch() -> str:
            reported = self.base_T_tcp()
            return envelope.flange_problem(reported) if envelope is not None and reported is not None else ""

        response = self._wait(robot_handle.get_result_async(), limits.motion_timeout, "robot motion", cancelled,
                              cancel_robot, watch)
        result = response.result
        if response.status != GoalStatus.STATUS_SUCCEEDED or result.status != MoveToPose.Result.REACHED:
            raise TargetingAborted(Status.ROBOT_FAILED, f"robot: {result.message or 'motion failed'}")
        return float(result.duration)

    def _wait(self, future, timeout: float, what: str, cancelled: Callable[[], bool], stop: Callable[[], None],
              watch: Callable[[], str] | None = None):
        """The result of a robot-client future; checks the robot, the cancel request, the timeout
        and ``watch()`` (a reason to stop the robot, or '') every 20 ms meanwhile; ``stop()``
        stops the robot."""
        deadline = time.monotonic() + timeout
        while not self._move.wait(future, 0.02):
            self.check_alive()
            if watch is not None and (problem := watch()):
                raise TargetingAborted(Status.DIVERGED, f"{problem}; {self._halt(stop)}")
            if cancelled():
                raise TargetingAborted(Status.CANCELED, f"canceled by the client; {self._halt(stop)}")
            if time.monotonic() > deadline:
                raise TargetingAborted(Status.ROBOT_FAILED, f"{what}: no answer within {timeout:.1f} s; "
                                       f"{self._halt(stop)}")
        return future.result()

    def _halt(self, stop: Callable[[], None]) -> str:
        """Stop the motion and wait until the arm is still (joint states received after the stop
        say so, within :data:`HALT_WAIT_S`); says how it went, for the goal's message."""
        stop()
        limits = self._limits()
        stopped_at = self._node.get_clock().now().nanoseconds * 1e-9
        deadline = time.monotonic() + HALT_WAIT_S
        with self._cond:
            while not (self._joint_stamp >= stopped_at and self._joint_speed <= limits.still_velocity):
                if time.monotonic() > deadline:
                    return f"the robot was told to stop but still moved after {HALT_WAIT_S:g} s"
                self._cond.wait(timeout=0.05)
        return "the robot was stopped"


class ArmClaim:
    """The arm claimed for one goal (:meth:`RobotLink.claim`); ``with claim:`` releases it at the end."""

    def __init__(self, release: Callable[[], None]) -> None:
        self._release = release
        self._released = False

    def release(self) -> None:
        """Give the arm up (once; later calls do nothing)."""
        if not self._released:
            self._released = True
            self._release()

    def __enter__(self) -> ArmClaim:
        return self

    def __exit__(self, *_exc) -> None:
        self.release()
