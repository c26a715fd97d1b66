"""lwr_sim's FollowJointTrajectory server (``/lwr/joint_trajectory_controller/follow_joint_trajectory``),
the ROS adapter of :mod:`lwr_sim.jtc`: it runs a goal as the node's one motion.

Every goal is accepted and then ends with its error code and error_string (where
joint_trajectory_controller rejects an invalid goal without a result): a client sees why. A new
goal preempts the running one (aborted INVALID_GOAL, "Current goal preempted by new incoming
action.") and starts from the arm's current state; cancel holds the arm where it is. A goal
while a MoveToPose motion runs or while the arm is claimed (``/lwr/claim_arm``) ends
INVALID_GOAL "busy: ..." before any motion; a MoveToPose goal while a trajectory runs ends BUSY.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from control_msgs.action import FollowJointTrajectory
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.duration import Duration
from rclpy.time import Time
from trajectory_msgs.msg import JointTrajectoryPoint

from lwr_sim import jtc
from lwr_sim.kinematics import JOINT_NAMES
from targeting_core import contract
from targeting_core.ros_actions import PromptActionServer
from targeting_core.ros_node import Param

Result = FollowJointTrajectory.Result

PREFIX = "joint_trajectory_controller."
PARAMETERS = (
    Param(PREFIX + "action_monitor_rate", 20.0, "Rate of FollowJointTrajectory feedback [Hz] (JTC's default)",
          0.1, 1000.0),
    Param(PREFIX + "update_rate", 100.0, "Controller rate at which tolerances are checked, in trajectory time [Hz]",
          1.0, 10000.0, read_only=True),
    Param(PREFIX + "tracking_delay", 0.005,
          "The simulated arm follows the setpoint this late [s of trajectory time] (0 = exactly)", 0.0, 1.0),
    Param(PREFIX + "constraints.stopped_velocity_tolerance", 0.01,
          "Default goal velocity tolerance of every joint [rad/s] (JTC's default)", 0.0, 10.0),
    Param(PREFIX + "constraints.goal_time", 0.0,
          "Default goal_time_tolerance [s] (0 = wait for the goal tolerance without a deadline, as JTC)", 0.0, 3600.0),
    Param(PREFIX + "constraints.trajectory", 0.0, "Default path position tolerance of every joint [rad] (0 = none)",
          0.0, 10.0),
    Param(PREFIX + "constraints.goal", 0.0, "Default goal position tolerance of every joint [rad] (0 = none)",
          0.0, 10.0),
)


def _seconds(duration) -> float:
    return duration.sec + duration.nanosec * 1e-9


def _goal_points(trajectory) -> list[jtc.GoalPoint]:
    return [jtc.GoalPoint(_seconds(p.time_from_start), list(p.positions), list(p.velocities),
                          list(p.accelerations), list(p.effort)) for p in trajectory.points]


def _point(q, qd, qdd, tau: float) -> JointTrajectoryPoint:
    return JointTrajectoryPoint(positions=[float(v) for v in q], velocities=[float(v) for v in qd],
                                accelerations=[float(v) for v in qdd],
                                time_from_start=Duration(seconds=max(0.0, tau)).to_msg())


class TrajectoryServer:
    """Serves FollowJointTrajectory for ``node`` (an LwrSimNode) over lwr_joint_1..7."""

    def __init__(self, node) -> None:
        self._node = node
        param = self._param
        nominal = node._nominal
        self._limits = jtc.JointLimits(tuple(JOINT_NAMES), nominal.lower, nominal.upper, nominal.velocity_limits)
        self._active: object | None = None  # the token of the goal that owns the motion (under node._lock)
        self._preempted: set[int] = set()
        self._tokens = threading.Lock()
        self._period = 1.0 / float(param("update_rate"))
        self._server = PromptActionServer(
            node, FollowJointTrajectory, contract.LWR_FOLLOW_JOINT_TRAJECTORY, execute_callback=self._execute,
            goal_callback=lambda _goal: GoalResponse.ACCEPT, cancel_callback=self._on_cancel,
            handle_accepted_callback=lambda handle: handle.execute(), callback_group=ReentrantCallbackGroup(),
            result_timeout=10, failure_result=self._failure_result)

    def _param(self, name: str):
        return self._node.get_parameter(PREFIX + name).value

    def _defaults(self) -> jtc.Tolerances:
        path = np.zeros((7, 3))
        goal = np.zeros((7, 3))
        path[:, 0] = float(self._param("constraints.trajectory"))
        goal[:, 0] = float(self._param("constraints.goal"))
        goal[:, 1] = float(self._param("constraints.stopped_velocity_tolerance"))
        return jtc.Tolerances(path, goal, float(self._param("constraints.goal_time")))

    def _on_cancel(self, _goal_handle) -> CancelResponse:
        self._node.get_logger().info("follow_joint_trajectory: cancel requested: holding the arm where it is")
        return CancelResponse.ACCEPT

    def _failure_result(self, message: str):
        return Result(error_code=Result.INVALID_GOAL, error_string=f"{message}; the arm holds where it is")

    def _end(self, goal_handle, code: int, message: str, succeed: bool = False):
        # One call site per severity: rclpy refuses a site whose severity changes between calls.
        if succeed:
            self._node.get_logger().info(f"follow_joint_trajectory: {message}")
            goal_handle.succeed()
        else:
            self._node.get_logger().warning(f"follow_joint_trajectory: {message}")
            goal_handle.abort()
        return Result(error_code=code, error_string=message)

    def _start(self, goal, token):
        """Validate the goal from the current state and make it the node's motion; returns
        (motion, refusal Verdict or None) with the tolerances."""
        node = self._node
        trajectory = goal.trajectory
        stamp = Time.from_msg(trajectory.header.stamp).nanoseconds * 1e-9
        now = node.get_clock().now().nanoseconds * 1e-9
        with node._lock:
            t_now = time.monotonic()
            node._log_lapsed_claim(t_now)
            refusal = node._claim.refusal("", t_now)
            if not refusal and node._busy and self._active is None:
                refusal = "busy: a MoveToPose motion is moving the arm; goal refused"
            if refusal:
                raise jtc.TrajectoryGoalError(jtc.INVALID_GOAL, refusal)
            q, qd, scatter = node._state_locked(t_now)
            time_scale = float(node.get_parameter("time_scale").value)
            spline = jtc.validate(list(trajectory.joint_names), _goal_points(trajectory), self._limits, q,
                                  qd * time_scale, stamp, now)
            tolerances = jtc.resolve_tolerances(
                self._defaults(), JOINT_NAMES,
                [(t.name, t.position, t.velocity, t.acceleration) for t in goal.path_tolerance],
                [(t.name, t.position, t.velocity, t.acceleration) for t in goal.goal_tolerance],
                _seconds(goal.goal_time_tolerance))
            motion = jtc.TrackedMotion(spline, float(self._param("tracking_delay")), time_scale,
                                       max(0.0, stamp - now) if stamp else 0.0)
            if self._active is not None:
                self._preempted.add(id(self._active))
            self._active = token
            node._busy = True
            node._scatter_from = scatter
            node._scatter_to = node._true.repeatability_offset(
                spline.positions[-1], float(node.get_parameter("repeatability_mm").value), node._rng)
            node._last_good = (q, scatter)
            node._trajectory = motion
            node._fault = None
            node._t0 = t_now
        return motion, tolerances, t_now

    def _execute(self, goal_handle):
        token = object()
        try:
            motion, tolerances, t0 = self._start(goal_handle.request, token)
        except jtc.TrajectoryGoalError as exc:
            return self._end(goal_handle, exc.code, f"refused: {exc}")
        self._node.get_logger().info(f"follow_joint_trajectory: {len(motion.trajectory.times) - 1} points over "
                                     f"{motion.trajectory.end_time:.3f} s (wall {motion.duration:.3f} s)")
        try:
            return self._run(goal_handle, motion, tolerances, t0, token)
        except BaseException:
            self._hold_if_owner(token)
            raise
        finally:
            with self._node._lock:
                self._preempted.discard(id(token))
                if self._active is token:
                    self._active = None
                    self._node._busy = False

    def _hold_if_owner(self, token) -> None:
        with self._node._lock:
            owner = self._active is token
        if owner:
            self._node._stop()

    def _run(self, goal_handle, motion: jtc.TrackedMotion, tolerances: jtc.Tolerances, t0: float, token):
        """Check the tolerances on a grid of the update period in trajectory time up to now, send
        feedback at the monitor rate, until a verdict, cancel, preemption or shutdown."""
        node = self._node
        feedback_period = 1.0 / float(self._param("action_monitor_rate"))
        next_feedback = 0.0
        checked = -math.inf  # the last trajectory time checked
        while True:
            with node._lock:
                preempted = id(token) in self._preempted
                fault = node._fault if node._trajectory is None else None
            if preempted:
                return self._end(goal_handle, Result.INVALID_GOAL, "Current goal preempted by new incoming action.")
            if goal_handle.is_cancel_requested:
                node._stop()
                goal_handle.canceled()
                node.get_logger().info("follow_joint_trajectory: canceled; the arm holds where it is")
                return Result(error_code=Result.SUCCESSFUL, error_string="canceled; the arm holds where it is")
            if fault is not None or not node.context.ok():
                node._stop()
                return self._end(goal_handle, Result.INVALID_GOAL,
                                 f"internal error: {fault or 'node shutting down'}; the arm holds where it is")
            elapsed = time.monotonic() - t0
            tau_now = motion.trajectory_time(elapsed)
            verdict, checked = self._check(motion, tolerances, checked, tau_now)
            if verdict is not None:
                if verdict.code != Result.SUCCESSFUL:
                    node._stop()
                return self._end(goal_handle, verdict.code, verdict.message, succeed=verdict.code == Result.SUCCESSFUL)
            if elapsed >= next_feedback:
                goal_handle.publish_feedback(self._feedback(motion, max(0.0, tau_now)))
                next_feedback = elapsed + feedback_period
            time.sleep(min(0.005, feedback_period))

    def _check(self, motion: jtc.TrackedMotion, tolerances, checked: float, tau_now: float):
        """The verdict over the update grid from after ``checked`` to ``tau_now`` (None: runs on)."""
        if tau_now < 0.0:
            return None, checked
        first = checked == -math.inf
        start = 0.0 if first else checked + self._period
        taus = np.arange(start, tau_now + 1e-12, self._period) if tau_now >= start else np.array([])
        for i, tau in enumerate(taus):
            verdict = jtc.check_tolerances(float(tau), motion.trajectory.end_time, self._error(motion, tau),
                                           tolerances, JOINT_NAMES, first_sample=first and i == 0)
            if verdict is not None:
                return verdict, float(tau)
        return None, float(taus[-1]) if len(taus) else checked

    @staticmethod
    def _error(motion: jtc.TrackedMotion, tau: float) -> np.ndarray:
        desired, actual = motion.desired(tau), motion.actual(tau)
        return np.column_stack([d - a for d, a in zip(desired, actual, strict=True)])

    def _feedback(self, motion: jtc.TrackedMotion, tau: float):
        desired, actual = motion.desired(tau), motion.actual(tau)
        feedback = FollowJointTrajectory.Feedback(joint_names=list(JOINT_NAMES))
        feedback.header.stamp = self._node.get_clock().now().to_msg()
        feedback.desired = _point(*desired, tau)
        feedback.actual = _point(*actual, tau)
        feedback.error = _point(*(d - a for d, a in zip(desired, actual, strict=True)), tau)
        return feedback
