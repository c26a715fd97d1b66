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
"""

from __future__ import annotations

import datetime
import importlib
import pathlib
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
)


class RecorderNode(Node):
    """Records the configured topics into one MCAP bag until shut down."""

    def __init__(self) -> None:
        super().__init__("recorder")
        value = declare_parameters(self, PARAMETERS)
        specs = [topics.parse_topic_entry(entry) for entry in value["topics"]]
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"topics lists a topic twice: {names}")
        output = pathlib.Path(value["output"]) if value["output"] else (
            pathlib.Path(value["output_dir"])
            / datetime.datetime.now().strftime("targeting_%Y%m%d_%H%M%S"))
        self.bag_path = output.resolve()
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self._typestore = bagfile.make_typestore()
        classes = {}
        for spec in specs:
            bagfile.ensure_type(self._typestore, spec.msgtype)
            classes[spec.name] = message_class(spec.msgtype)

        self.bag_path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._last_stamp_ns = 0
        self._writer = bagfile.CrashSafeWriter(self.bag_path, compression=value["compression"],
                                               chunk_size=value["chunk_size_kib"] * 1024)
        self._writer.set_custom_data("run_config", value["run_config"])
        self._writer.set_custom_data("seed", value["seed"])
        self._writer.set_custom_data("git_describe", value["git_describe"] or git_describe())
        self._writer.set_custom_data("recorder_started",
                                     datetime.datetime.now().astimezone().isoformat(timespec="seconds"))
        self._writer.open()
        self._connections = {}
        for spec in specs:
            self._connections[spec.name] = self._writer.add_connection(
                spec.name, spec.msgtype, typestore=self._typestore,
                offered_qos_profiles=[topics.rosbags_qos(spec.qos)])
        self._writer.flush()
        # Never added to an executor: its subscriptions only queue, and _take_all empties them.
        self._inputs = Node(f"{self.get_name()}_inputs", context=self.context,
                            start_parameter_services=False)
        self._subscription_by_topic = {}
        for spec in specs:
            self._subscription_by_topic[spec.name] = self._inputs.create_subscription(
                classes[spec.name], spec.name, lambda *_: None, rclpy_qos(spec.qos), raw=True)
        self._take_timer = self.create_timer(value["take_period"], self._take_all)
        self._flush_timer = self.create_timer(value["flush_period"], self.flush)
        self.get_logger().info(f"recording {len(specs)} topics to {self.bag_path}")

    def _stamp(self, info) -> int:
        """Bag time of a message: when the middleware received it (system time, as rosbag2
        records), or the node's clock when it follows /clock (use_sim_time)."""
        if self._use_sim_time or not info:
            return self.get_clock().now().nanoseconds
        return int(info["received_timestamp"])

    def _take_all(self) -> None:
        """Timer: record what arrived since the last take."""
        with self._lock:
            if self._writer.storage is not None:
                self._take_queued()

    def _take_queued(self) -> int:
        """Write every message queued on any topic, in reception order (caller holds the
        lock); returns how many."""
        batch = []
        for topic, subscription in self._subscription_by_topic.items():
            try:
                taken = self._drain(subscription)
            except Exception as exc:  # noqa: BLE001 - middleware already gone: keep what we have
                self.get_logger().warning(f"{topic}: could not take queued messages: {exc}")
                continue
            connection = self._connections[topic]
            batch += [(stamp_ns, connection, data) for stamp_ns, data in taken]
        batch.sort(key=lambda item: item[0])
        for stamp_ns, connection, data in batch:
            self._write(connection, stamp_ns, data)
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
            self._writer.flush()

    def close_bag(self) -> None:
        """Record what is still queued, then write the bag's summary and final metadata;
        idempotent."""
        with self._lock:
            if self._writer.storage is None:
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
