"""``scripts/replay BAG [--rate R] [--topics ...] [--loop] [--into-live-graph]``: republish a recorded bag.

Every recorded topic (or those given) is published again with the QoS it was recorded with,
each message's CDR bytes as recorded, at its recorded time scaled by ``1/R``; ``/clock``
(rosgraph_msgs/Clock) carries the recorded time so nodes with ``use_sim_time`` follow it.
Stops at the end of the bag (or, with ``--loop``, starts again until Ctrl-C).

Before the first message it watches the graph: if another node already publishes one of
those topics (a live graph on this domain), it refuses without publishing anything, naming
them, unless ``--into-live-graph`` is given (recorded poses fed to live nodes make their goals
act on the past).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pathlib
import signal
import sys
import time


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scripts/replay",
        description="Republish the topics of a recorded bag with their recorded timing, "
                    "plus /clock, then stop.")
    parser.add_argument("bag", type=pathlib.Path, help="bag directory (or its .mcap file)")
    parser.add_argument("--rate", type=float, default=1.0, metavar="R",
                        help="playback speed: 2 plays twice as fast (default 1)")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="replay only these topics (default: all recorded topics)")
    parser.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    parser.add_argument("--delay", type=float, default=1.0, metavar="S",
                        help="seconds to wait after creating the publishers, so subscribers "
                             "discover them before the first message (default 1)")
    parser.add_argument("--clock-hz", type=float, default=100.0, metavar="HZ",
                        help="how often /clock is published while playing, in wall time "
                             "(default 100; 0: no /clock)")
    parser.add_argument("--into-live-graph", action="store_true",
                        help="replay even when other nodes on this domain already publish the bag's topics "
                             "(default: refuse, naming them; replay on a fresh ROS_DOMAIN_ID instead)")
    return parser


class _Stop(Exception):
    """Raised at the next check after SIGINT / SIGTERM."""


class _StopFlag:
    """Set by the signal handler, checked between messages and every <= 50 ms of waiting:
    playback never has an exception thrown into library code it happens to be running."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, _signum, _frame) -> None:
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise _Stop

    def sleep(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.check()
            time.sleep(min(left, 0.05))
        self.check()


def _message_class(msgtype: str):
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not args.rate > 0.0:
        print("replay: error: --rate must be > 0", file=sys.stderr)
        return 2
    if args.delay < 0.0 or args.clock_hz < 0.0:
        print("replay: error: --delay and --clock-hz must be >= 0", file=sys.stderr)
        return 2
    # Ctrl-C / SIGTERM end the replay between two messages (our own flag, not rclpy's handler,
    # which would invalidate the context under a publish call), from the start: a signal while
    # the bag is still being opened is a clean stop too, not a KeyboardInterrupt.
    stop = _StopFlag()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    from targeting_bag.bagfile import BagError, open_bag
    from targeting_bag.playback import topic_plans

    try:
        with open_bag(args.bag) as bag:
            plans = topic_plans(bag, args.topics)
            if bag.cut_short:
                print(f"replay: warning: bag cut short ({bag.cut_short_reason}); "
                      "replaying what it holds", file=sys.stderr)
    except BagError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 1
    try:
        return _play(args, plans, stop)
    except BagError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 1


class _ClockPublisher:
    """``/clock`` at the bag's time, at most every ``1/clock_hz`` of wall time (none at 0 Hz)."""

    def __init__(self, node, clock_hz: float) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self._clock_class = Clock
        self._pub = node.create_publisher(Clock, "/clock", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)) if clock_hz > 0 else None
        self.period = 1.0 / clock_hz if clock_hz > 0 else float("inf")
        self.last = -float("inf")
        """Wall time (monotonic) of the last /clock published."""

    def publish(self, stamp_ns: int) -> None:
        if self._pub is not None:
            msg = self._clock_class()
            msg.clock.sec, msg.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
            self._pub.publish(msg)
            self.last = time.monotonic()

    def due(self, now: float) -> bool:
        return now - self.last >= self.period


def _publishers(node, plans) -> dict:
    """A publisher per planned topic whose type is installed, with the QoS it was recorded with."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    publishers = {}
    for plan in plans:
        try:
            msg_class = _message_class(plan.msgtype)
        except (ImportError, AttributeError, ValueError):
            node.get_logger().warning(f"{plan.name}: type {plan.msgtype} is not installed; not replayed")
            continue
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=max(plan.depth, 10 if not plan.transient_local else 1),
            reliability=ReliabilityPolicy.RELIABLE if plan.reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if plan.transient_local else DurabilityPolicy.VOLATILE)
        publishers[plan.name] = node.create_publisher(msg_class, plan.name, qos)
    return publishers


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
"""rmw's node name of an endpoint discovered before its node's name."""
NAMING_WAIT_S = 3.0
"""How long a live publisher found before its node's name is given to be named (1 s was too
short once on a loaded machine: the refusal said "a node not yet named")."""


def _live_publishers(node, topics) -> dict[str, list[str]]:
    """``{topic: [node, ...]}`` of the publishers of ``topics`` that are not this node's."""
    own = (node.get_name(), node.get_namespace())
    live = {}
    for topic in topics:
        nodes = [f"{info.node_namespace.rstrip('/')}/{info.node_name}" if info.node_name != UNKNOWN_NODE
                 else "a node not yet named" for info in node.get_publishers_info_by_topic(topic)
                 if (info.node_name, info.node_namespace) != own]
        if nodes:
            live[topic] = nodes
    return live


def _wait_to_start(args, node, topics, stop: _StopFlag) -> dict[str, list[str]]:
    """Wait ``--delay`` (at least LIVE_CHECK_S unless ``--into-live-graph``) for subscribers to
    discover the publishers, watching for live publishers of ``topics``; returns those found
    (once their nodes' names are known, or :data:`NAMING_WAIT_S` later), empty when the replay may start."""
    from targeting_bag.playback import LIVE_CHECK_S

    if args.into_live_graph:
        stop.sleep(args.delay)
        return {}
    deadline = time.monotonic() + max(args.delay, LIVE_CHECK_S)
    while True:
        live = _live_publishers(node, topics)
        if live and not any("a node not yet named" in nodes for nodes in live.values()):
            return live
        if live:
            deadline = min(deadline, time.monotonic() + NAMING_WAIT_S)
        left = deadline - time.monotonic()
        if left <= 0:
            return live
        stop.sleep(min(left, 0.05))


def _play_once(args, publishers: dict, counts: dict[str, int], clock: _ClockPublisher, stop: _StopFlag) -> None:
    """The bag once through, each message at its recorded time scaled by ``1/rate``."""
    from targeting_bag.bagfile import open_bag
    from targeting_bag.playback import Pacer

    with open_bag(args.bag) as bag:
        pacer = None
        for conn, stamp_ns, raw in bag.raw_messages(list(publishers)):
            if pacer is None:
                pacer = Pacer(args.rate, stamp_ns, time.monotonic())
                clock.publish(stamp_ns)
            due = pacer.due(stamp_ns)
            while (now := time.monotonic()) < due:
                if clock.due(now):
                    clock.publish(pacer.bag_time_ns(now))
                stop.sleep(min(due - now, clock.period, 0.05))
            if clock.due(time.monotonic()):
                clock.publish(stamp_ns)
            stop.check()
            publishers[conn.topic].publish(bytes(raw))
            counts[conn.topic] += 1
        if pacer is not None:
            clock.publish(stamp_ns)


def _play(args, plans, stop: _StopFlag) -> int:
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from targeting_bag.playback import live_publishers_error

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node(f"replay_{os.getpid()}")  # its own name: other nodes' publishers are told apart by name
    publishers = _publishers(node, plans)
    clock = _ClockPublisher(node, args.clock_hz)
    counts = {name: 0 for name in publishers}
    node.get_logger().info(f"replaying {args.bag} at rate {args.rate:g}: "
                           f"{', '.join(f'{p.name} ({p.count})' for p in plans if p.name in publishers)}")
    started = time.monotonic()
    code = 0
    try:
        live = _wait_to_start(args, node, [*publishers, *(["/clock"] if args.clock_hz > 0 else [])], stop)
        if live:
            print(f"replay: error: {live_publishers_error(live, os.environ.get('ROS_DOMAIN_ID', '0'))}",
                  file=sys.stderr, flush=True)
            code = 1
        else:
            _play_all(args, publishers, counts, clock, stop)
    except (_Stop, KeyboardInterrupt):
        pass
    finally:
        total = sum(counts.values())
        print(f"replay: published {total} messages in {time.monotonic() - started:.1f} s "
              f"({', '.join(f'{t} {n}' for t, n in counts.items() if n) or 'none'})", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return code


def _play_all(args, publishers: dict, counts: dict[str, int], clock: _ClockPublisher, stop: _StopFlag) -> None:
    """The bag once (or, with ``--loop``, until stopped), then the reliable topics acknowledged."""
    from rclpy.duration import Duration
    from rclpy.qos import ReliabilityPolicy

    _play_once(args, publishers, counts, clock, stop)
    while args.loop:
        _play_once(args, publishers, counts, clock, stop)
    # Give reliable subscribers time to receive the last messages before the publishers go.
    for pub in publishers.values():
        if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
            pub.wait_for_all_acked(Duration(seconds=2.0))


if __name__ == "__main__":
    sys.exit(main())
