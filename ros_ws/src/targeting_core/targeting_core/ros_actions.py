"""An rclpy ActionClient that does not lose responses under a MultiThreadedExecutor.

rclpy 7.1.6's ActionClient sends a goal, cancel or result request and only then records
its sequence number; an executor thread that takes the response in between finds no
pending request, logs "Ignoring unexpected goal response" and drops it, and the caller
waits forever. Seen here on loaded machines, about once per hundred goals. This subclass
holds a lock from before each send until the request is recorded, and makes the response
handler wait for that lock, so a response is handled only after its request is known.

Both classes also cut one executor wake-up from each step of a goal. rclpy runs a future's
done callbacks as new executor tasks, so a caller woken by a done callback, or a result
response sent by one, waits for another pass of the Python executor: 2-15 ms per step on a
node that also takes 100 Hz streams. :meth:`SafeActionClient.wait` wakes the caller as soon
as the response is handled, and :class:`PromptActionServer` sends the result response as
soon as the goal finishes.

:class:`PromptActionServer` also guards its execute callback: rclpy answers a callback that
raised with the Result's default values (for MoveToPose, status 0 = REACHED and an empty
message), so a crashed goal would read as a success. Every server of the project says what
its failure result is instead.
"""

from __future__ import annotations

import inspect
import threading
import traceback
from collections.abc import Callable

from rclpy.action import ActionClient, ActionServer
from rclpy.qos import QoSProfile, qos_profile_services_default

REQUEST_QOS = QoSProfile(history=qos_profile_services_default.history, depth=1000,
                         reliability=qos_profile_services_default.reliability,
                         durability=qos_profile_services_default.durability)
"""Queues of an action's goal, result and cancel services (and of a busy service's requests):
rclpy's default keeps the last 10, so a burst of goals (50 MoveToPose at once) dropped 40
requests or their answers unseen."""
_REQUEST_PROFILES = ("goal_service_qos_profile", "result_service_qos_profile", "cancel_service_qos_profile")


class SafeActionClient(ActionClient):
    """Drop-in ActionClient; see the module docstring for the race it closes."""

    def __init__(self, *args, **kwargs) -> None:
        self._request_lock = threading.RLock()
        self._handled = threading.Condition()
        for profile in _REQUEST_PROFILES:
            kwargs.setdefault(profile, REQUEST_QOS)
        super().__init__(*args, **kwargs)

    def wait(self, future, timeout: float) -> bool:
        """Block until ``future`` (from this client's send_goal_async, get_result_async or
        cancel_goal_async) is done, at most ``timeout`` s; returns whether it is done."""
        with self._handled:
            return self._handled.wait_for(lambda: future.done() or future.cancelled(), timeout)

    def send_goal_async(self, goal, feedback_callback=None, goal_uuid=None):
        with self._request_lock:
            return super().send_goal_async(goal, feedback_callback=feedback_callback, goal_uuid=goal_uuid)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    async def execute(self, taken_data):
        with self._request_lock:  # wait until any request being sent has been recorded
            pass
        try:
            return await super().execute(taken_data)
        finally:
            with self._handled:
                self._handled.notify_all()


class PromptActionServer(ActionServer):
    """ActionServer whose result futures run their done callbacks inline: the response to a
    pending get_result request goes out from the thread that finished the goal.

    ``failure_result(message)`` (required) builds the Result of a goal whose execute callback
    raised or returned no Result: one with a failure status set explicitly (never the
    message's default when that means success) and ``message`` saying what happened. The
    goal is then aborted, unless the callback already ended it."""

    def __init__(self, node, action_type, action_name, execute_callback, *,
                 failure_result: Callable[[str], object], **kwargs) -> None:
        if not callable(failure_result):
            raise TypeError("failure_result must be callable: message -> the action's Result")
        self._failure_result = failure_result
        for profile in _REQUEST_PROFILES:
            kwargs.setdefault(profile, REQUEST_QOS)
        super().__init__(node, action_type, action_name, execute_callback, **kwargs)

    def notify_execute(self, goal_handle, execute_callback) -> None:
        callback = execute_callback if execute_callback is not None else self._execute_callback
        super().notify_execute(goal_handle, None if callback is None else self._guarded(callback))

    def _guarded(self, execute_callback):
        if inspect.iscoroutinefunction(execute_callback):
            async def run_async(goal_handle):
                try:
                    return self._checked(goal_handle, await execute_callback(goal_handle))
                except Exception as exc:  # noqa: BLE001 - any error must still end the goal as failed
                    return self._failed(goal_handle, exc)
            return run_async

        def run(goal_handle):
            try:
                return self._checked(goal_handle, execute_callback(goal_handle))
            except Exception as exc:  # noqa: BLE001 - any error must still end the goal as failed
                return self._failed(goal_handle, exc)
        return run

    def _checked(self, goal_handle, result):
        if isinstance(result, self._action_type.Result):
            return result
        return self._fail(goal_handle, f"internal error: the execute callback returned {type(result).__name__}, "
                                       "not a Result")

    def _failed(self, goal_handle, exc: Exception):
        message = f"internal error: {type(exc).__name__}: {exc}"
        self._logger.error(f"goal failed: {message}\n{traceback.format_exc()}")
        return self._fail(goal_handle, message)

    def _fail(self, goal_handle, message: str):
        if goal_handle.is_active:
            goal_handle.abort()
        try:
            return self._failure_result(message)
        except Exception as exc:  # noqa: BLE001 - the goal has ended; say so in the log at least
            self._logger.error(f"failure_result raised {exc!r}; the result holds only the message")
            result = self._action_type.Result()
            if hasattr(result, "message"):
                result.message = message
            return result

    def add_future(self, future) -> None:
        pass  # a future with no executor invokes its callbacks directly (rclpy.task.Future)

    def remove_future(self, future) -> None:
        pass
