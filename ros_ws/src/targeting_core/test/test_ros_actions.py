"""SafeActionClient.wait and PromptActionServer over the real middleware (one process, two
nodes): results arrive whether they are asked for before or after the goal ends, a goal's
result is no longer served once result_timeout has passed since it ended (and the server
goes on serving), and a goal whose execute callback raises ends aborted with the server's
failure result. The tests wait on what the server reports, never on the clock."""

import threading
import time

import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup

from targeting_core.ros_actions import PromptActionServer, SafeActionClient
from targeting_interfaces.action import MoveToPose

pytestmark = pytest.mark.graph

RESULT_TIMEOUT_S = 1


def _failure(message):
    return MoveToPose.Result(status=MoveToPose.Result.CANCELED, message=message)


class _GoalEvents:
    """What the server did with one accepted goal."""

    def __init__(self) -> None:
        self.ended = threading.Event()  # its result is ready
        self.expired = threading.Event()  # result_timeout passed: the server forgot it
        self.expired_at = None  # time.monotonic() of the expiry


class _ObservedServer(PromptActionServer):
    """A PromptActionServer that reports, through rclpy's own hooks, when each accepted
    goal's result is ready (its result future is done), when a result request has been
    handled, and when a goal expired (its result future is removed)."""

    def __init__(self, *args, **kwargs) -> None:
        self.goals: list[_GoalEvents] = []  # in the order the goals were accepted
        self._futures = []
        self.result_requested = threading.Event()
        super().__init__(*args, **kwargs)

    def add_future(self, future) -> None:  # called with each accepted goal's result future
        super().add_future(future)
        events = _GoalEvents()
        self.goals.append(events)
        self._futures.append(future)
        future.add_done_callback(lambda _future: events.ended.set())

    def remove_future(self, future) -> None:  # called when the goal expires
        super().remove_future(future)
        events = self.goals[self._futures.index(future)]
        events.expired_at = time.monotonic()
        events.expired.set()

    async def execute(self, taken_data):
        await super().execute(taken_data)
        if "result" in taken_data:
            self.result_requested.set()


@pytest.fixture
def pair(ros):
    """An _ObservedServer whose goals end when ``release`` is set, and a client."""
    release = threading.Event()

    def execute(handle):
        if not release.wait(10.0):
            handle.abort()
            return MoveToPose.Result(status=MoveToPose.Result.CANCELED, message="never released")
        if handle.is_cancel_requested:
            handle.canceled()
            return MoveToPose.Result(status=MoveToPose.Result.CANCELED, message="canceled")
        handle.succeed()
        return MoveToPose.Result(status=MoveToPose.Result.REACHED, message=f"done {handle.request.duration_scale}")

    server = _ObservedServer(ros.node("prompt_server"), MoveToPose, "/probe/move", execute_callback=execute,
                             goal_callback=lambda _g: GoalResponse.ACCEPT,
                             cancel_callback=lambda _h: CancelResponse.ACCEPT,
                             handle_accepted_callback=lambda h: h.execute(),
                             callback_group=ReentrantCallbackGroup(), result_timeout=RESULT_TIMEOUT_S,
                             failure_result=_failure)
    client = SafeActionClient(ros.node("prompt_client"), MoveToPose, "/probe/move")
    assert client.wait_for_server(timeout_sec=20.0)
    return client, server, release


def _accepted(client, scale):
    send = client.send_goal_async(MoveToPose.Goal(duration_scale=scale))
    assert client.wait(send, 10.0) and send.result().accepted
    return send.result()


def _result(client, handle):
    """The get_result response for ``handle`` (a new request each call)."""
    future = handle.get_result_async()
    assert client.wait(future, 10.0)
    return future.result()


def test_result_asked_for_before_the_goal_ends(pair):
    client, server, release = pair
    handle = _accepted(client, 1.0)
    result = handle.get_result_async()
    assert server.result_requested.wait(10.0)
    assert not server.goals[0].ended.is_set() and not result.done()  # the request waits for the goal
    release.set()
    assert client.wait(result, 10.0)
    assert result.result().result.message == "done 1.0"


def test_result_asked_for_after_the_goal_ended(pair):
    client, server, release = pair
    release.set()
    handle = _accepted(client, 2.0)
    assert server.goals[0].ended.wait(10.0)  # its result is ready before anyone asks
    assert not server.result_requested.is_set()
    assert _result(client, handle).result.message == "done 2.0"


def test_many_goals_and_expiry(pair):
    """Sequential goals each get their own result; result_timeout after a goal, the server
    forgets it: a result request for it is answered STATUS_UNKNOWN (remove_future must not
    raise), and the server keeps serving new goals."""
    client, server, release = pair
    release.set()
    handles, sent_at = [], []
    for i in range(5):
        sent_at.append(time.monotonic())  # before the server stamps the goal and ends it
        handles.append(_accepted(client, float(i)))
        response = _result(client, handles[-1])
        assert response.status == GoalStatus.STATUS_SUCCEEDED and response.result.message == f"done {float(i)}"
    for events, sent in zip(server.goals, sent_at, strict=True):
        assert events.expired.wait(10.0), "a finished goal never expired"
        assert events.expired_at - sent >= RESULT_TIMEOUT_S, "a goal expired before result_timeout"
    for handle in handles:
        assert _result(client, handle).status == GoalStatus.STATUS_UNKNOWN
    assert _result(client, _accepted(client, 9.0)).result.message == "done 9.0"


def test_cancel_through_wait(pair):
    client, _, release = pair
    handle = _accepted(client, 3.0)
    cancel = handle.cancel_goal_async()
    assert client.wait(cancel, 10.0)
    assert len(cancel.result().goals_canceling) == 1
    release.set()
    assert _result(client, handle).result.message == "canceled"


def test_a_raising_execute_callback_ends_the_goal_with_the_failure_result(ros):
    """Without the guard rclpy sends the Result's default (MoveToPose: status 0 = REACHED,
    empty message) for a callback that raised: the failure must not read as success."""
    def execute(handle):
        scale = handle.request.duration_scale
        if scale == 1.0:
            raise ZeroDivisionError("boom")
        if scale == 2.0:
            return None
        if scale == 3.0:
            handle.succeed()
            raise RuntimeError("after the goal succeeded")
        handle.succeed()
        return MoveToPose.Result(status=MoveToPose.Result.REACHED, message="done")

    server_node = ros.node("guarded_server")
    PromptActionServer(server_node, MoveToPose, "/probe/guarded", execute_callback=execute,
                       callback_group=ReentrantCallbackGroup(), failure_result=_failure)
    client = SafeActionClient(ros.node("guarded_client"), MoveToPose, "/probe/guarded")
    assert client.wait_for_server(timeout_sec=20.0)

    def run(scale):
        send = client.send_goal_async(MoveToPose.Goal(duration_scale=scale))
        assert client.wait(send, 10.0) and send.result().accepted
        result = send.result().get_result_async()
        assert client.wait(result, 10.0)
        return result.result().status, result.result().result

    status, result = run(1.0)
    assert status == GoalStatus.STATUS_ABORTED
    assert result.status == MoveToPose.Result.CANCELED and "ZeroDivisionError: boom" in result.message
    status, result = run(2.0)
    assert status == GoalStatus.STATUS_ABORTED
    assert result.status == MoveToPose.Result.CANCELED and "returned None" in result.message
    status, result = run(3.0)  # too late to abort: the result still says it failed
    assert result.status == MoveToPose.Result.CANCELED and "after the goal succeeded" in result.message
    status, result = run(4.0)  # the server goes on serving
    assert status == GoalStatus.STATUS_SUCCEEDED and result.message == "done"


def test_a_server_must_say_what_a_failure_result_is(ros):
    with pytest.raises(TypeError, match="failure_result"):
        PromptActionServer(ros.node("unguarded_server"), MoveToPose, "/probe/unguarded",
                           execute_callback=lambda handle: MoveToPose.Result())
