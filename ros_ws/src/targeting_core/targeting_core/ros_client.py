"""One blocking client of the graph, for every CLI, the demo, the sweeps and the tests.

A :class:`GraphClient` owns a private rclpy context (its own ROS domain if asked), one node
and a MultiThreadedExecutor spinning in a thread. It calls services with a timeout, sends
action goals with feedback and cancels them when they time out, sets parameters of other
nodes, and keeps the latest message of a topic. Clients and subscriptions live until
:meth:`GraphClient.close`, which stops the executor before destroying anything: destroying
an action client while an executor spins it crashes rclpy 7.1.6 ("action client pointer is
invalid"). It never calls ``spin_until_future_complete``, which leaks a task per call there.

Every failure is a :class:`GraphError` that says what did not answer.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from action_msgs.msg import GoalStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node

from targeting_core import contract
from targeting_core.ros_actions import SafeActionClient
from targeting_core.ros_node import PolledSubscriptions, RCLError, qos_profile, tune_interpreter

SERVICE_MATCH_S = 0.2
"""Pause before a new service or action client's first request, for the server to match its
response readers: when the request topic is discovered first, the response of a request sent
at once is lost and the caller waits for its whole timeout."""
SERVER_CHECK_S = 0.5
"""How often a client waiting for a goal's result checks that its action server is there."""
SERVER_GONE_S = 2.0
"""An action server absent from the graph this long during a goal has died: the wait ends."""
CANCEL_END_S = 10.0
"""How long a client that cancels a goal (Ctrl-C, its timeout) waits for the goal to end."""
SPIN_PERIOD_S = 0.1
"""The spinning thread's longest wait before it checks whether :meth:`GraphClient.close` asked it to stop."""
CLOSE_WAIT_S = 2.0
"""How long :meth:`GraphClient.close` waits for callbacks already handed to the executor's threads."""


class GraphError(RuntimeError):
    """A service, action, parameter or topic of the graph did not answer as asked."""


class GoalRejected(GraphError):
    """An action server answered the goal and refused it (busy, or the goal is not valid)."""


class GoalInterrupted(KeyboardInterrupt):
    """Ctrl-C while a goal ran: the goal was canceled and waited for; the message says how it ended."""


@dataclasses.dataclass
class GoalOutcome:
    """How an action goal ended: the GoalStatus code, its result message, and its id."""

    status: int
    result: Any
    goal_id: bytes

    @property
    def succeeded(self) -> bool:
        return self.status == GoalStatus.STATUS_SUCCEEDED


def _goal_status_name(status: int) -> str:
    names = {v: n[len("STATUS_"):] for n, v in vars(GoalStatus).items() if n.startswith("STATUS_")}
    return names.get(status, str(status))


_PARAMETER_TYPES = ((bool, ParameterType.PARAMETER_BOOL, "bool_value"),
                    (int, ParameterType.PARAMETER_INTEGER, "integer_value"),
                    (float, ParameterType.PARAMETER_DOUBLE, "double_value"),
                    (str, ParameterType.PARAMETER_STRING, "string_value"))
_ARRAY_TYPES = {bool: (ParameterType.PARAMETER_BOOL_ARRAY, "bool_array_value"),
                int: (ParameterType.PARAMETER_INTEGER_ARRAY, "integer_array_value"),
                float: (ParameterType.PARAMETER_DOUBLE_ARRAY, "double_array_value"),
                str: (ParameterType.PARAMETER_STRING_ARRAY, "string_array_value")}


def parameter_value(value: Any) -> ParameterValue:
    """A ParameterValue of a Python bool, int, float, str or list of one of them."""
    if isinstance(value, (list, tuple)):
        item = type(value[0]) if value else float
        if item not in _ARRAY_TYPES:
            raise GraphError(f"parameter value {value!r}: unsupported array type {item.__name__}")
        kind, field = _ARRAY_TYPES[item]
        return ParameterValue(type=kind, **{field: [item(v) for v in value]})
    for python_type, kind, field in _PARAMETER_TYPES:  # bool before int: bool is an int
        if type(value) is python_type or (python_type is float and isinstance(value, float)):
            return ParameterValue(type=kind, **{field: value})
    raise GraphError(f"parameter value {value!r}: unsupported type {type(value).__name__}")


class GraphClient:
    """A private context, a node and an executor thread; see the module docstring.

    ``domain_id`` None keeps ``ROS_DOMAIN_ID`` of the environment. ``num_threads=1`` spins a
    SingleThreadedExecutor: callbacks run on the spinning thread itself, one thread hop less
    per message. Topic subscriptions are ``polled`` by default
    (:class:`targeting_core.ros_node.PolledSubscriptions`: a sixth of the executor's CPU per
    message, queues of at least ``ros_node.POLLED_DEPTH``, callbacks on the polling thread up to a
    poll period late); ``polled=False`` has the executor spin them, for receivers that measure
    latency or arrival times. Use it as a context manager, or call :meth:`close`.
    """

    def __init__(self, name: str = "graph_client", *, domain_id: int | None = None,
                 num_threads: int = 4, polled: bool = True) -> None:
        tune_interpreter()
        self.context = rclpy.Context()
        if domain_id is None:
            rclpy.init(context=self.context)
        else:
            rclpy.init(context=self.context, domain_id=domain_id)
        self.executor = (SingleThreadedExecutor(context=self.context) if num_threads == 1 else
                         MultiThreadedExecutor(num_threads=num_threads, context=self.context))
        self.node = Node(name, context=self.context)
        self.executor.add_node(self.node)
        self._nodes = [self.node]
        self._actions: dict[tuple[Any, str], SafeActionClient] = {}
        self._services: dict[tuple[Any, str], Any] = {}
        self._matched: set[tuple[Any, str]] = set()
        self._latest: dict[str, tuple[threading.Condition, list]] = {}
        self._publishers: dict[tuple[Any, str], Any] = {}
        self._lock = threading.Lock()
        self._closing = False
        self._polled = polled
        self._inputs: PolledSubscriptions | None = None
        self._inputs_lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, name=f"{name}-executor", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        """Spin until :meth:`close` asks to stop (checked every :data:`SPIN_PERIOD_S`): the
        executor is shut down only once nothing spins it (rclpy 7.1.6's shutdown under a
        spinning thread destroys its guard condition under the callbacks in flight)."""
        try:
            while not self._closing and self.context.ok():
                self.executor.spin_once(timeout_sec=SPIN_PERIOD_S)
        except (ExternalShutdownException, RCLError):
            pass  # the context went down: a signal

    # ------------------------------------------------------------------ lifetime

    def __enter__(self) -> GraphClient:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the executor, then destroy clients, nodes and the context (idempotent)."""
        if self._thread is None:
            return
        self._closing = True
        if self._inputs is not None:
            self._inputs.close()
        self._thread.join(timeout=5.0)
        self._thread = None
        in_flight = self._callbacks_in_flight(CLOSE_WAIT_S)
        self.executor.shutdown(timeout_sec=5.0)
        for client in self._actions.values():
            client.destroy()
        for node in self._nodes:
            node.destroy_node()
        if self.context.ok():
            self.context.shutdown()
        for task in in_flight:  # finished on entities destroyed under it: the close's own doing
            if task.done():
                task.exception()

    def _callbacks_in_flight(self, timeout: float) -> list:
        """Wait for the callbacks the executor handed to its threads before it stopped.

        rclpy 7.1.6's ``Executor.shutdown`` does not wait for them (its wait is skipped once the
        shutdown flag is set) and ``MultiThreadedExecutor`` never stops its thread pool, so a
        callback dispatched just before a close ran on destroyed entities and its task printed
        "The following exception was never retrieved: cannot use Destroyable" at exit. Returns
        the tasks, for their exceptions to be fetched once everything is destroyed (a callback
        still running after ``timeout`` may meet a destroyed entity: the close's own doing)."""
        tasks = list(getattr(self.executor, "_futures", ()))
        deadline = time.monotonic() + timeout
        while any(not task.done() for task in tasks) and time.monotonic() < deadline:
            time.sleep(0.005)
        pool = getattr(self.executor, "_executor", None)
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
        return tasks

    def add_node(self, node) -> None:
        """Spin another node of this context (``context=client.context``) until close."""
        self._nodes.append(node)
        self.executor.add_node(node)

    def now(self):
        """The node's clock as a ``builtin_interfaces/Time``."""
        return self.node.get_clock().now().to_msg()

    def graph(self) -> tuple[set[str], set[str], set[str]]:
        """The names of the nodes, topics and services this client has discovered."""
        return ({name for name in self.node.get_node_names()},
                {name for name, _ in self.node.get_topic_names_and_types()},
                {name for name, _ in self.node.get_service_names_and_types()})

    # ------------------------------------------------------------------ waiting

    @staticmethod
    def wait(future, timeout: float, what: str = "future"):
        """The result of an rclpy future; GraphError after ``timeout`` s."""
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            raise GraphError(f"{what}: no answer within {timeout:g} s")
        return future.result()

    @staticmethod
    def wait_until(predicate: Callable[[], Any], timeout: float, what: str = "condition",
                   period: float = 0.02):
        """Poll ``predicate`` until it returns a truthy value, which is returned."""
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                raise GraphError(f"{what} not met within {timeout:g} s")
            time.sleep(period)

    # ------------------------------------------------------------------ services

    def service(self, srv_type, name: str):
        """The (cached) service client of ``name``."""
        with self._lock:
            key = (srv_type, name)
            if key not in self._services:
                self._services[key] = self.node.create_client(srv_type, name)
            return self._services[key]

    def call(self, srv_type, name: str, request=None, timeout: float = 10.0,
             server_timeout: float = 10.0):
        """Call service ``name`` and return its response."""
        client = self.service(srv_type, name)
        if not client.wait_for_service(timeout_sec=server_timeout):
            raise GraphError(f"no service {name} within {server_timeout:g} s (is scripts/bringup running?)")
        key = (srv_type, name)
        self._first_request(key)
        return self.wait(client.call_async(request if request is not None else srv_type.Request()),
                         timeout, f"service {name}")

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout: float = 10.0) -> None:
        """Set parameters of node ``node_name`` (``targeting``, ``/tracker_sim``, ...); raises
        GraphError naming each one the node refused."""
        request = SetParameters.Request(parameters=[
            Parameter(name=name, value=parameter_value(value)) for name, value in values.items()])
        response = self.call(SetParameters, contract.set_parameters_service(node_name.lstrip("/")),
                             request, timeout)
        refused = [f"{name}: {r.reason}" for name, r in zip(values, response.results, strict=False)
                   if not r.successful]
        if refused:
            raise GraphError(f"/{node_name.lstrip('/')} refused " + "; ".join(refused))

    def _first_request(self, key) -> None:
        """Pause once per client before its first request (:data:`SERVICE_MATCH_S`)."""
        with self._lock:
            first = key not in self._matched
            self._matched.add(key)
        if first:
            time.sleep(SERVICE_MATCH_S)

    # ------------------------------------------------------------------ actions

    def action(self, action_type, name: str) -> SafeActionClient:
        """The (cached) action client of ``name``."""
        with self._lock:
            key = (action_type, name)
            if key not in self._actions:
                self._actions[key] = SafeActionClient(self.node, action_type, name)
            return self._actions[key]

    def send_goal(self, action_type, name: str, goal, timeout: float, server_timeout: float = 10.0,
                  on_feedback: Callable[[Any], None] | None = None,
                  on_accepted: Callable[[Any], None] | None = None) -> GoalOutcome:
        """Send ``goal`` to action ``name`` and block until it ends.

        ``on_feedback`` gets each feedback message, ``on_accepted`` the goal handle. A goal
        not done within ``timeout`` s is canceled and GraphError raised; so is a rejected goal.
        """
        client = self.action(action_type, name)
        if not client.wait_for_server(timeout_sec=server_timeout):
            raise GraphError(f"no action server {name} within {server_timeout:g} s "
                             "(is scripts/bringup running?)")
        self._first_request((action_type, name))
        deadline = time.monotonic() + timeout
        feedback = (lambda msg: on_feedback(msg.feedback)) if on_feedback else None
        sent = client.send_goal_async(goal, feedback_callback=feedback)
        try:
            answered = client.wait(sent, timeout)
        except KeyboardInterrupt:
            if client.wait(sent, CANCEL_END_S) and sent.result().accepted:
                handle = sent.result()
                ended = self._cancel_and_wait(client, handle, handle.get_result_async())
                raise GoalInterrupted(f"{name}: interrupted: goal canceled{ended}") from None
            raise GoalInterrupted(f"{name}: interrupted before the goal was accepted") from None
        if not answered:
            raise GraphError(f"{name}: the goal was not answered within {timeout:g} s")
        handle = sent.result()
        if not handle.accepted:
            raise GoalRejected(f"{name}: the goal was rejected (is another goal running?)")
        result = None
        try:
            if on_accepted is not None:
                on_accepted(handle)
            result = handle.get_result_async()
            if not self._wait_result(client, result, name, deadline):
                ended = self._cancel_and_wait(client, handle, result)
                raise GraphError(f"{name}: no result within {timeout:g} s (goal canceled{ended})")
        except KeyboardInterrupt:
            # Ctrl-C: the goal must not go on moving the robot after its client is gone.
            ended = self._cancel_and_wait(client, handle, result if result is not None else handle.get_result_async())
            raise GoalInterrupted(f"{name}: interrupted: goal canceled{ended}") from None
        response = result.result()
        return GoalOutcome(response.status, response.result, bytes(handle.goal_id.uuid))

    def _wait_result(self, client: SafeActionClient, result, name: str, deadline: float) -> bool:
        """Wait for a goal's result until ``deadline``; GraphError when its server leaves the graph
        meanwhile (for :data:`SERVER_GONE_S`: a server that died never answers)."""
        gone_since = None
        while not client.wait(result, min(SERVER_CHECK_S, max(0.0, deadline - time.monotonic()))):
            if time.monotonic() >= deadline:
                return False
            if client.server_is_ready():
                gone_since = None
            elif gone_since is None:
                gone_since = time.monotonic()
            elif time.monotonic() - gone_since > SERVER_GONE_S:
                raise GraphError(f"{name}: the action server left the graph during the goal "
                                 f"(no server for {SERVER_GONE_S:g} s: did its node stop?)")
        return True

    def _cancel_and_wait(self, client: SafeActionClient, handle, result) -> str:
        """Cancel a running goal and wait until it ended (:data:`CANCEL_END_S`); says how it ended."""
        client.wait(handle.cancel_goal_async(), CANCEL_END_S)
        if client.wait(result, CANCEL_END_S):
            return f", it ended {_goal_status_name(result.result().status)}"
        return f", and it did not end within {CANCEL_END_S:g} s"

    def cancel(self, handle, timeout: float = 5.0) -> None:
        """Ask the server to cancel the goal of ``handle`` and wait for its answer."""
        self.wait(handle.cancel_goal_async(), timeout, "cancel")

    # ------------------------------------------------------------------ topics

    def subscribe(self, msg_type, topic: str, callback: Callable[[Any], None], qos=None):
        """Subscribe to ``topic`` until close; ``qos`` a profile or a contract QoS kind
        (default: the contract's for the topic, else reliable)."""
        profile = self._qos(topic, qos)
        if not self._polled:
            return self.node.create_subscription(msg_type, topic, callback, profile)
        with self._inputs_lock:  # not self._lock: latest() holds it while it subscribes
            if self._inputs is None:
                self._inputs = PolledSubscriptions(self.node, f"{self.node.get_name()}_inputs", [])
        return self._inputs.add(msg_type, topic, callback, profile)

    def publish(self, msg_type, topic: str, msg, subscribers: int = 0, timeout: float = 10.0, qos=None) -> None:
        """Publish ``msg`` on ``topic`` (the publisher kept until close; QoS as :meth:`subscribe`)
        once ``subscribers`` readers are matched, and wait until every reliable reader has
        acknowledged it: latched state such as a calibration is in place when this returns."""
        with self._lock:
            key = (msg_type, topic)
            if key not in self._publishers:
                self._publishers[key] = self.node.create_publisher(msg_type, topic, self._qos(topic, qos))
            publisher = self._publishers[key]
        self.wait_until(lambda: publisher.get_subscription_count() >= subscribers, timeout,
                        f"{subscribers} subscriber(s) of {topic}")
        publisher.publish(msg)
        if not publisher.wait_for_all_acked(Duration(seconds=timeout)):
            raise GraphError(f"{topic}: not acknowledged by every subscriber within {timeout:g} s")

    def collect(self, msg_type, topic: str, qos=None) -> list:
        """A list that every message of ``topic`` is appended to, from now until close."""
        received: list = []
        self.subscribe(msg_type, topic, received.append, qos)
        return received

    def latest(self, msg_type, topic: str, timeout: float = 10.0, qos=None):
        """The newest message of ``topic`` (the first call subscribes and waits for one)."""
        with self._lock:
            if topic not in self._latest:
                box: tuple[threading.Condition, list] = (threading.Condition(), [])
                self._latest[topic] = box

                def on_message(msg, box=box):
                    with box[0]:
                        box[1][:] = [msg]
                        box[0].notify_all()

                self.subscribe(msg_type, topic, on_message, qos)
            condition, slot = self._latest[topic]
        with condition:
            if not condition.wait_for(lambda: bool(slot), timeout):
                raise GraphError(f"no message on {topic} within {timeout:g} s")
            return slot[0]

    @staticmethod
    def _qos(topic: str, qos):
        if qos is None:
            spec = contract.TOPICS_BY_NAME.get(topic)
            return qos_profile(spec.qos if spec else contract.RELIABLE)
        return qos_profile(qos) if isinstance(qos, str) else qos


__all__ = ["SERVICE_MATCH_S", "SERVER_GONE_S", "CANCEL_END_S",
           "GoalInterrupted", "GoalOutcome", "GoalRejected", "GraphClient", "GraphError", "parameter_value"]
