"""SafeActionClient.wait and PromptActionServer over the real middleware (one process, two
nodes): results arrive whether they are asked for before or after the goal ends, expired
goals are forgotten without errors, and a goal whose execute callback raises ends aborted
with the server's failure result."""

import threading
import time

import pytest
from action_msgs.msg import GoalStatus
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup

from targeting_core.ros_actions import PromptActionServer, SafeActionClient
from targeting_interfaces.action import MoveToPose

pytestmark = pytest.mark.graph


def _failure(message):
    return MoveToPose.Result(status=MoveToPose.Result.CANCELED, message=message)


@pytest.fixture
def pair(ros):
    """A PromptActionServer whose goals end when ``release`` is set, and a client."""
    release = threading.Event()
    executed = []

    def execute(handle):
        executed.append(handle.request.duration_scale)
        if not release.wait(10.0):
            handle.abort()
            return MoveToPose.Result(status=MoveToPose.Result.CANCELED, message="never released")
        if handle.is_cancel_requested:
            handle.canceled()
            return MoveToPose.Result(status=MoveToPose.Result.CANCELED, message="canceled")
        handle.succeed()
        return MoveToPose.Result(status=MoveToPose.Result.REACHED, message=f"done {handle.request.duration_scale}")

    server_node = ros.node("prompt_server")
    PromptActionServer(server_node, MoveToPose, "/probe/move", execute_callback=execute,
                       goal_callback=lambda _g: GoalResponse.ACCEPT,
                       cancel_callback=lambda _h: CancelResponse.ACCEPT,
                       handle_accepted_callback=lambda h: h.execute(),
                       callback_group=ReentrantCallbackGroup(), result_timeout=1, failure_result=_failure)
    client = SafeActionClient(ros.node("prompt_client"), MoveToPose, "/probe/move")
    assert client.wait_for_server(timeout_sec=20.0)
    return client, release, executed


def test_result_asked_for_before_the_goal_ends(pair):
    client, release, _ = pair
    send = client.send_goal_async(MoveToPose.Goal(duration_scale=1.0))
    assert client.wait(send, 10.0) and send.result().accepted
    result = send.result().get_result_async()
    assert not client.wait(result, 0.3)  # the goal is still running: wait must time out
    release.set()
    assert client.wait(result, 10.0)
    assert result.result().result.message == "done 1.0"


def test_result_asked_for_after_the_goal_ended(pair):
    client, release, executed = pair
    release.set()
    send = client.send_goal_async(MoveToPose.Goal(duration_scale=2.0))
    assert client.wait(send, 10.0)
    deadline = time.monotonic() + 10.0
    while executed != [2.0] and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)  # the goal has ended; its result future is done before anyone asks
    result = send.result().get_result_async()
    assert client.wait(result, 10.0)
    assert result.result().result.message == "done 2.0"


def test_many_goals_and_expiry(pair):
    """Sequential goals each get their own result; after result_timeout (1 s) the server
    forgets them (remove_future must not raise) and keeps serving."""
    client, release, _ = pair
    release.set()
    for i in range(5):
        send = client.send_goal_async(MoveToPose.Goal(duration_scale=float(i)))
        assert client.wait(send, 10.0)
        result = send.result().get_result_async()
        assert client.wait(result, 10.0)
        assert result.result().result.message == f"done {float(i)}"
    time.sleep(2.5)  # past the result timeout: the server expires the five goals
    send = client.send_goal_async(MoveToPose.Goal(duration_scale=9.0))
    assert client.wait(send, 10.0)
    result = send.result().get_result_async()
    assert client.wait(result, 10.0)
    assert result.result().result.message == "done 9.0"


def test_cancel_through_wait(pair):
    client, release, _ = pair
    send = client.send_goal_async(MoveToPose.Goal(duration_scale=3.0))
    assert client.wait(send, 10.0)
    cancel = send.result().cancel_goal_async()
    assert client.wait(cancel, 10.0)
    assert len(cancel.result().goals_canceling) == 1
    release.set()
    result = send.result().get_result_async()
    assert client.wait(result, 10.0)
    assert result.result().result.message == "canceled"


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
