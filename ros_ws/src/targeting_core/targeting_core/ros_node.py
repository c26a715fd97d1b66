"""What every node of the graph shares: its ``main()``, its parameter declarations, its QoS.

* :func:`run_node` is every node's ``main()``: interpreter tuning, init, a
  MultiThreadedExecutor, the stop rules of rclpy 7.1.6, ordered shutdown.
* :class:`Param` and :func:`declare_parameters`: one way to declare a node's parameters
  (type, description, range, read-only) and log their values at start.
* :func:`qos_profile`: the rclpy profile of a QoS kind of :mod:`targeting_core.contract`.
* :class:`OnDemandSubscriptions`: streams a node subscribes to only while a job needs them.
* :class:`PolledSubscriptions`: high-rate streams taken by a polling thread, not the executor.

rclpy's signal handler shuts the context down while the executor may be inside its wait;
``spin()`` then raises RCLError ("the given context is not valid") instead of
ExternalShutdownException. Once the context is down that is a normal stop.
"""

from __future__ import annotations

import copy
import dataclasses
import pathlib
import sys
import threading
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_action_status_default,
    qos_profile_sensor_data,
)

from targeting_core import contract

RCLError = rclpy_implementation.RCLError
"""What rclpy's C layer raises; ``spin()`` raises it when a signal shut the context down."""

GIL_SWITCH_INTERVAL_S = 0.0002
"""How long a busy Python thread keeps the GIL before another may take it (CPython: 5 ms)."""


def tune_interpreter() -> None:
    """Shorten the GIL switch interval for the nodes' many threads.

    An executor thread woken by a response, or a publisher thread at its deadline, waits up
    to the switch interval while another thread runs Python; with CPython's 5 ms that wait
    lands on every hop of an action round trip, and a MultiThreadedExecutor starves its
    subscriptions.
    """
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)


def run_node(node_class: Callable[[], Any], args=None, num_threads: int = 4,
             startup_errors: tuple[type[BaseException], ...] = (ValueError, OSError)) -> None:
    """Run one node until a signal stops it: the ``main()`` of every node of the graph.

    ``num_threads`` 1 spins a SingleThreadedExecutor. ``node_class()`` builds the node after
    ``rclpy.init``; one of ``startup_errors`` raised
    there is a configuration error (a bad parameter, a missing file): its message is printed
    and the process exits with code 2. A node that must release something before its
    publishers go (a recorder closing its bag) does it in ``destroy_node``, which runs after
    the executor stopped.
    """
    tune_interpreter()
    rclpy.init(args=args)
    try:
        node = node_class()
    except startup_errors as exc:
        print(f"{pathlib.Path(sys.argv[0]).name}: cannot start: {exc}", flush=True)
        rclpy.try_shutdown()
        raise SystemExit(2) from None
    executor = SingleThreadedExecutor() if num_threads == 1 else MultiThreadedExecutor(num_threads=num_threads)
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RCLError, RuntimeError):
        # The signal handler shut the context down mid-wait (RCLError) or mid-take (rclpy's
        # take_message RuntimeError): once the context is down that is a normal stop.
        if rclpy.ok():
            raise
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


# ------------------------------------------------------------------------------ parameters

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_ARRAY_TYPES = {bool: ParameterType.PARAMETER_BOOL_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                float: ParameterType.PARAMETER_DOUBLE_ARRAY, str: ParameterType.PARAMETER_STRING_ARRAY}


@dataclasses.dataclass(frozen=True)
class Param:
    """One node parameter: its default fixes its type (an int default of a float parameter is
    written ``1.0``); ``low``/``high`` bound numbers; ``read_only`` ones are read at start."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False

    def typed_default(self):
        """The default as declared: tuples become lists, an int default of a parameter with
        a float range becomes a float (scene files write ``0`` for ``0.0``)."""
        if isinstance(self.default, tuple):
            return list(self.default)
        if type(self.default) is int and isinstance(self.low, float):
            return float(self.default)
        return self.default

    def descriptor(self) -> ParameterDescriptor:
        default = self.typed_default()
        if isinstance(default, (list, tuple)):
            kind = _ARRAY_TYPES[type(default[0]) if default else float]
        else:
            kind = _TYPES[type(default)]
        descriptor = ParameterDescriptor(type=kind, description=self.description, read_only=self.read_only)
        if self.low is not None or self.high is not None:
            if kind == ParameterType.PARAMETER_INTEGER:
                descriptor.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
            elif kind == ParameterType.PARAMETER_DOUBLE:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high))]
            else:
                raise ValueError(f"parameter {self.name}: a range needs a number default")
        return descriptor


def declare_parameters(node, params: Iterable[Param]) -> dict[str, Any]:
    """Declare ``params`` on ``node``, log each value, and return them by name."""
    values = {}
    for param in params:
        values[param.name] = node.declare_parameter(param.name, param.typed_default(), param.descriptor()).value
        node.get_logger().info(f"parameter {param.name} = {values[param.name]}")
    return values


# ------------------------------------------------------------------------------------- QoS

def qos_profile(kind: str) -> QoSProfile:
    """The rclpy QoS profile of a QoS kind of :mod:`targeting_core.contract`."""
    if kind == contract.SENSOR_DATA:
        return qos_profile_sensor_data
    if kind == contract.RELIABLE:
        return QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    if kind == contract.TRANSIENT_LOCAL:
        return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                          reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    if kind == contract.ACTION_STATUS:
        return qos_profile_action_status_default
    raise ValueError(f"unknown QoS kind {kind!r} (one of {', '.join(contract.QOS_KINDS)})")


def topic_qos(topic: str) -> QoSProfile:
    """The QoS profile a topic of the graph contract is published with."""
    return qos_profile(contract.TOPICS_BY_NAME[topic].qos)


# ------------------------------------------------------------------------- subscriptions


class OnDemandSubscriptions:
    """Subscriptions that exist only while some job holds them: ``with streams: ...``.

    rclpy's executor spends about a millisecond of CPU per message and subscription (measured
    with ``bench/bench_executor.py``: five 100 Hz streams cost a node most of a core), so a
    node that reads the tracker and the robot only during a job — a sample, a calibration —
    subscribes for the job and leaves the cores to the nodes at work the rest of the time.
    ``specs`` are ``(msg_type, topic, callback, qos)``; holds nest (counted) and may come from
    several threads. A new subscription sees messages published after it matched: callers
    wait for fresh data, as they would anyway; ``on_open`` runs before the first hold
    subscribes (e.g. to drop what the buffers kept from the last job).
    """

    def __init__(self, node, specs: Iterable[tuple[type, str, Callable[[Any], None], QoSProfile]],
                 callback_group=None, on_open: Callable[[], None] | None = None) -> None:
        self._node, self._specs, self._group, self._on_open = node, list(specs), callback_group, on_open
        self._lock = threading.Lock()
        self._holders = 0
        self._subscriptions: list[Any] = []

    @property
    def open(self) -> bool:
        return self._holders > 0

    def __enter__(self) -> OnDemandSubscriptions:
        with self._lock:
            if self._holders == 0:
                if self._on_open is not None:
                    self._on_open()
                # No QoS event handlers: rclpy 7.1.6's executor cannot skip a destroyed one while
                # it builds its wait set (InvalidHandle kills the spin); subscriptions it can.
                self._subscriptions = [self._node.create_subscription(
                    msg_type, topic, callback, qos, callback_group=self._group,
                    event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
                    for msg_type, topic, callback, qos in self._specs]
            self._holders += 1
        return self

    def __exit__(self, *exc_info) -> None:
        with self._lock:
            self._holders -= 1
            if self._holders == 0:
                for subscription in self._subscriptions:
                    self._node.destroy_subscription(subscription)
                self._subscriptions = []


POLLED_DEPTH = 100
"""Least queue of a polled stream: a second of frames at 100 Hz."""


def deepened(qos: QoSProfile, depth: int = POLLED_DEPTH) -> QoSProfile:
    """``qos`` with a keep-last queue of at least ``depth`` (a copy: rclpy's predefined
    profiles are shared objects)."""
    if qos.history != HistoryPolicy.KEEP_LAST or qos.depth >= depth:
        return qos
    deep = copy.copy(qos)
    deep.depth = depth
    return deep


class PolledSubscriptions:
    """High-rate streams taken by polling (the recorder's way, for typed messages).

    The subscriptions live on a helper node ``name`` that no executor spins; a thread takes
    every queued message each ``period_s`` and hands it to its callback, in the order of the
    specs. rclpy's executor spends about a millisecond per message on its wait set and task
    machinery (``bench/bench_executor.py``); a poll costs the take (deserialisation) alone,
    and adds at most a period of latency. Each stream's queue is at least :data:`POLLED_DEPTH`
    (:func:`deepened`), so a poll that a busy machine delays loses nothing. :meth:`add` adds a
    stream later; ``close()`` stops the thread and the helper node.
    """

    MAX_PER_POLL = 500

    def __init__(self, node, name: str, specs: Iterable[tuple[type, str, Callable[[Any], None], QoSProfile]],
                 period_s: float = 0.004) -> None:
        self._logger = node.get_logger()
        self._inputs = Node(name, context=node.context, start_parameter_services=False, enable_rosout=False)
        self._lock = threading.Lock()
        self._streams: list[tuple[Any, Callable[[Any], None]]] = []
        for spec in specs:
            self.add(*spec)
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"{name}-poll", daemon=True)
        self._thread.start()

    def add(self, msg_type, topic: str, callback: Callable[[Any], None], qos: QoSProfile):
        """One more stream (any time); returns its subscription."""
        subscription = self._inputs.create_subscription(msg_type, topic, _ignore, deepened(qos))
        with self._lock:
            self._streams = [*self._streams, (subscription, callback)]
        return subscription

    def _run(self) -> None:
        while not self._stop.wait(self._period_s):
            for subscription, callback in self._streams:
                try:
                    with subscription.handle:
                        for _ in range(self.MAX_PER_POLL):
                            taken = subscription.handle.take_message(subscription.msg_type, False)
                            if taken is None:
                                break
                            callback(taken[0])
                except InvalidHandle:  # the context is going down
                    return
                except Exception as exc:  # noqa: BLE001 - a bad message must not stop the stream
                    self._logger.error(f"{subscription.topic_name}: {exc!r}", throttle_duration_sec=5.0)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        try:
            self._inputs.destroy_node()
        except InvalidHandle:
            pass


def _ignore(_msg) -> None:
    """The callback of a polled subscription: never called (no executor spins its node)."""


__all__ = ["GIL_SWITCH_INTERVAL_S", "POLLED_DEPTH", "OnDemandSubscriptions", "Param", "PolledSubscriptions", "RCLError",
           "declare_parameters", "deepened", "qos_profile", "run_node", "topic_qos", "tune_interpreter"]
