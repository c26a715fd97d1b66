"""The ``/recorder`` node: records the graph's topics into a rosbag2 bag with MCAP storage.

Subscribes by known type (topics without a publisher yet are recorded once one appears) with
``raw=True``, so each message's CDR bytes go into the bag untouched, stamped with the time
the middleware received it (the node's clock instead under ``use_sim_time``). The
subscriptions live on a helper node that no executor spins: a timer takes every queued
message each ``take_period`` (the middleware keeps queueing meanwhile), which costs a
fraction of one executor wake-up per message. The bag is flushed every ``flush_period``
seconds to a state rosbags can read (see :class:`targeting_bag.bagfile.CrashSafeWriter`);
SIGINT / SIGTERM close it with its full summary; after a SIGKILL it is readable up to its
last flush.

With ``standby`` it is the launcher's warm replacement for a recorder that may die
(``scripts/bringup --record --respawn``): started, subscribed and matched beforehand, it keeps
the last ``standby_buffer_s`` of messages in memory and writes nothing; SIGUSR1 makes it open
its bag with the buffered messages received after the last one the dead recorder flushed
(``follows``), so a SIGKILL costs no start-up, discovery or matching time (a cold restart
lost ~1.9 s of every topic).
"""

from __future__ import annotations

import collections
import datetime
import importlib
import pathlib
import signal
import threading

from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from targeting_bag import bagfile, topics
from targeting_bag.provenance import git_describe
from targeting_core import contract
from targeting_core.ros_node import Param, declare_parameters, run_node

MAX_DRAIN = 500
"""Most messages taken from one subscription in one take (more than its queue holds)."""


def rclpy_qos(kind: str) -> QoSProfile:
    """The rclpy subscription QoS of a contract QoS kind: the publishers'
    reliability and durability, with a deeper queue so bursts are not dropped while the
    recorder writes."""
    offered = topics.rosbags_qos(kind)
    reliable = offered.reliability == topics.QosReliability.RELIABLE
    latched = offered.durability == topics.QosDurability.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10 if latched else 200,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Type``; raises ValueError if it is not installed."""
    package, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"message type {msgtype} is not installed ({exc})") from None


PARAMETERS = (
    Param("output", "", "Path of the bag directory to create (must not exist); empty: "
          "output_dir/targeting_<date>_<time>", read_only=True),
    Param("output_dir", "bags", "Folder for bags when 'output' is empty", read_only=True),
    Param("topics", [spec.name for spec in contract.TOPICS],
          "Topics to record: '/name' for a topic of the graph contract, or '/name:pkg/msg/Type[:qos]' "
          f"(qos: {', '.join(contract.QOS_KINDS)}) for any other", read_only=True),
    Param("run_config", "", "The run's configuration (text, e.g. YAML), stored as bag metadata", read_only=True),
    Param("seed", "", "The run's random seed(s), stored as bag metadata", read_only=True),
    Param("git_describe", "", "Code version stored as bag metadata; empty: git describe of the "
          "checkout this package runs from", read_only=True),
    Param("flush_period", 0.5, "Seconds between flushes to disk: at most this much is lost on a SIGKILL",
          0.05, 60.0, read_only=True),
    Param("take_period", 0.01, "Seconds between takes of the queued messages of every topic "
          "(each queue holds 200; 0.01 s is 4 frames of a 400 Hz stream)", 0.001, 0.2, read_only=True),
    Param("chunk_size_kib", 256, "MCAP chunk size [KiB]: a chunk is closed when it grows past this",
          4, 65536, read_only=True),
    Param("compression", "zstd", "MCAP chunk compression: 'zstd' or 'none'", read_only=True),
    Param("standby", False, "Start as a warm standby: subscribed, keeping the last standby_buffer_s of messages "
          "in memory and writing nothing until SIGUSR1, then recording (the launcher's replacement for a "
          "recorder that dies: no start-up, discovery or matching when it is needed)", read_only=True),
    Param("follows", "", "Standby: the bag of the recorder it replaces; on taking over, only messages received "
          "after the last one flushed there are written (empty: every buffered message)", read_only=True),
    Param("standby_buffer_s", 5.0, "Standby: seconds of messages kept (must cover the replaced recorder's "
          "flush_period and the launcher's reaction)", 1.0, 60.0, read_only=True),
)


class RecorderNode(Node):
    """Records the configured topics into one MCAP bag until shut down; with ``standby``, a
    warm replacement that buffers until SIGUSR1 tells it to take over."""

    def __init__(self) -> None:
        super().__init__("recorder")
        value = declare_parameters(self, PARAMETERS)
        self._specs = [topics.parse_topic_entry(entry) for entry in value["topics"]]
        names = [s.name for s in self._specs]
        if len(set(names)) != len(names):
            raise ValueError(f"topics lists a topic twice: {names}")
        self._value = value
        self.bag_path = self._output_path() if value["output"] or not value["standby"] else None
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self._typestore = bagfile.make_typestore()
        classes = {}
        for spec in self._specs:
            bagfile.ensure_type(self._typestore, spec.msgtype)
            classes[spec.name] = message_class(spec.msgtype)
        self._custom_data = {"run_config": value["run_config"], "seed": value["seed"],
                             "git_describe": value["git_describe"] or git_describe()}
        self._lock = threading.Lock()
        self._last_stamp_ns = 0
        self._writer = None
        self._connections = {}
        self._buffer: collections.deque = collections.deque()
        """Standby: (stamp, topic, CDR bytes) of the last standby_buffer_s, oldest first."""
        self._takeover = threading.Event()
        if value["standby"]:
            signal.signal(signal.SIGUSR1, lambda *_: self._takeover.set())
        else:
            self._open_bag()
        # Never added to an executor: its subscriptions only queue, and _take_all empties them.
        self._inputs = Node(f"{self.get_name()}_inputs", context=self.context,
                            start_parameter_services=False)
        self._subscription_by_topic = {}
        for spec in self._specs:
            self._subscription_by_topic[spec.name] = self._inputs.create_subscription(
                classes[spec.name], spec.name, lambda *_: None, rclpy_qos(spec.qos), raw=True)
        self._take_timer = self.create_timer(value["take_period"], self._take_all)
        self._flush_timer = self.create_timer(value["flush_period"], self.flush)
        if value["standby"]:
            self.get_logger().info(
                f"standby: subscribed to {len(self._specs)} topics, keeping the last "
                f"{value['standby_buffer_s']:g} s; SIGUSR1 starts the bag {self.bag_path or 'in output_dir'}")
        else:
            self.get_logger().info(f"recording {len(self._specs)} topics to {self.bag_path}")

    def _output_path(self) -> pathlib.Path:
        value = self._value
        output = pathlib.Path(value["output"]) if value["output"] else (
            pathlib.Path(value["output_dir"]) / datetime.datetime.now().strftime("targeting_%Y%m%d_%H%M%S"))
        return output.resolve()

    def _open_bag(self) -> None:
        """Create the bag with a connection per topic, flushed: readable from the start."""
        if self.bag_path is None:
            self.bag_path = self._output_path()
        self.bag_path.parent.mkdir(parents=True, exist_ok=True)
        writer = bagfile.CrashSafeWriter(self.bag_path, compression=self._value["compression"],
                                         chunk_size=self._value["chunk_size_kib"] * 1024)
        for key, text in self._custom_data.items():
            writer.set_custom_data(key, text)
        writer.set_custom_data("recorder_started",
                               datetime.datetime.now().astimezone().isoformat(timespec="seconds"))
        writer.open()
        for spec in self._specs:
            self._connections[spec.name] = writer.add_connection(
                spec.name, spec.msgtype, typestore=self._typestore,
                offered_qos_profiles=[topics.rosbags_qos(spec.qos)])
        writer.flush()
        self._writer = writer

    def _take_over(self) -> None:
        """Standby told to record (caller holds the lock): open the bag and write what was
        received after the last message the recorder it replaces flushed (``follows``)."""
        follows = self._value["follows"]
        cutoff_ns = bagfile.last_flushed_ns(pathlib.Path(follows)) if follows else 0
        try:
            self._open_bag()
        except (bagfile.BagError, OSError) as exc:
            self.get_logger().error(f"standby cannot take over: {exc}")
            raise SystemExit(2) from None
        batch = [*self._buffer, *self._collect()]
        self._buffer.clear()
        kept = [item for item in batch if item[0] > cutoff_ns]
        for stamp_ns, topic, data in kept:
            self._write(self._connections[topic], stamp_ns, data)
        self._writer.flush()
        after = f" after the last one {follows} flushed" if follows else ""
        self.get_logger().info(f"recording {len(self._specs)} topics to {self.bag_path} (standby taking over: "
                               f"{len(kept)} buffered messages received{after})")

    def _buffer_queued(self) -> None:
        """Standby: keep what arrived, dropping what is older than standby_buffer_s."""
        self._buffer.extend(self._collect())
        if self._buffer:
            oldest_ns = self._buffer[-1][0] - int(self._value["standby_buffer_s"] * 1e9)
            while self._buffer[0][0] < oldest_ns:
                self._buffer.popleft()

    def _stamp(self, info) -> int:
        """Bag time of a message: when the middleware received it (system time, as rosbag2
        records), or the node's clock when it follows /clock (use_sim_time)."""
        if self._use_sim_time or not info:
            return self.get_clock().now().nanoseconds
        return int(info["received_timestamp"])

    def _take_all(self) -> None:
        """Timer: record (or, in standby, buffer) what arrived since the last take."""
        with self._lock:
            if self._writer is None:
                if self._takeover.is_set():
                    self._take_over()
                else:
                    self._buffer_queued()
            elif self._writer.storage is not None:
                self._take_queued()

    def _collect(self) -> list[tuple[int, str, bytes]]:
        """(stamp, topic, CDR bytes) of every message queued on any topic, in reception order."""
        batch = []
        for topic, subscription in self._subscription_by_topic.items():
            try:
                taken = self._drain(subscription)
            except Exception as exc:  # noqa: BLE001 - middleware already gone: keep what we have
                self.get_logger().warning(f"{topic}: could not take queued messages: {exc}")
                continue
            batch += [(stamp_ns, topic, data) for stamp_ns, data in taken]
        batch.sort(key=lambda item: item[0])
        return batch

    def _take_queued(self) -> int:
        """Write every message queued on any topic, in reception order (caller holds the
        lock); returns how many."""
        batch = self._collect()
        for stamp_ns, topic, data in batch:
            self._write(self._connections[topic], stamp_ns, data)
        return len(batch)

    def _write(self, connection, stamp_ns: int, data: bytes) -> None:
        """Write with a non-decreasing bag time (caller holds the lock). Queues of different
        topics are drained at different moments, so a reception stamp can be older than one
        already written; a bag cut short has no index, and its readers need time order, so
        such a message is recorded at the latest time written so far (microseconds later)."""
        stamp_ns = max(stamp_ns, self._last_stamp_ns)
        self._last_stamp_ns = stamp_ns
        self._writer.write(connection, stamp_ns, data)

    def _drain(self, subscription) -> list[tuple[int, bytes]]:
        """Take the messages queued on ``subscription``: (reception stamp, CDR bytes)."""
        taken = []
        try:
            with subscription.handle:
                for _ in range(MAX_DRAIN):
                    msg_info = subscription.handle.take_message(subscription.msg_type, True)
                    if msg_info is None:
                        break
                    taken.append((self._stamp(msg_info[1]), msg_info[0]))
        except InvalidHandle:  # destroyed while shutting down
            pass
        return taken

    def flush(self) -> None:
        """Put everything received so far on disk as a readable bag."""
        with self._lock:
            if self._writer is not None:
                self._writer.flush()

    def close_bag(self) -> None:
        """Record what is still queued, then write the bag's summary and final metadata;
        idempotent."""
        with self._lock:
            if self._writer is None or self._writer.storage is None:
                return
            drained = self._take_queued()
            if drained:
                self.get_logger().info(f"recorded {drained} messages still queued at shutdown")
            self._writer.close()
            counts = {c.topic: self._writer.counts[c.id] for c in self._writer.connections}
        total = sum(counts.values())
        per_topic = ", ".join(f"{t} {n}" for t, n in counts.items() if n)
        self.get_logger().info(f"closed {self.bag_path}: {total} messages ({per_topic or 'none'})")

    def destroy_node(self) -> None:
        self.close_bag()
        self._inputs.destroy_node()
        super().destroy_node()


def main(args=None) -> None:
    # One executor thread: the takes run on a timer, the subscriptions on an unspun node.
    run_node(RecorderNode, args, num_threads=1, startup_errors=(ValueError, bagfile.BagError, OSError))


if __name__ == "__main__":
    main()
