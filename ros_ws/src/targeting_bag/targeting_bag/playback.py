"""What replay publishes and when (ROS-free): the topics of a bag, their QoS, and the wall
time each recorded message is due at a given rate."""

from __future__ import annotations

import dataclasses

from rosbags.interfaces import QosDurability, QosReliability

from targeting_bag.bagfile import BagError, OpenBag


@dataclasses.dataclass(frozen=True)
class TopicPlan:
    """One topic to republish: its type and the QoS its recording says it was offered with."""

    name: str
    msgtype: str
    reliable: bool
    transient_local: bool
    depth: int
    count: int


LATCHED_HISTORY_LIMIT = 100
"""Most messages of one transient-local topic the replayer keeps for late subscribers."""


def latched_depth(offered, count: int) -> int:
    """History depth of a transient-local topic as replayed: every message it recorded (up to
    :data:`LATCHED_HISTORY_LIMIT`). Recorded, such a topic may have had several publishers, each
    keeping its last message (``/tf_static`` from lwr_sim, calibration and targeting, markers from
    tracker_sim and targeting); replayed through one publisher, a depth of one would leave a late
    subscriber only the last of them."""
    return max(1, int(offered.depth or 1), min(count, LATCHED_HISTORY_LIMIT))


def topic_plans(bag: OpenBag, only: list[str] | None = None) -> list[TopicPlan]:
    """The topics to replay (all, or those in ``only``; BagError names any not in the bag)."""
    topics = bag.topics()
    if only:
        missing = [t for t in only if t not in topics]
        if missing:
            raise BagError(f"{bag.path}: no topic {', '.join(missing)} in the bag "
                           f"(it has {', '.join(sorted(topics))})")
    qos = bag.qos()
    counts = {c.topic: c.msgcount for c in bag.connections}
    plans = []
    for name, msgtype in topics.items():
        if only and name not in only:
            continue
        offered = qos.get(name) or []
        first = offered[0] if offered else None
        latched = first is not None and first.durability == QosDurability.TRANSIENT_LOCAL
        if latched:
            depth = latched_depth(first, counts.get(name, 0))
        else:
            depth = max(1, int(first.depth)) if first is not None and first.depth else 10
        plans.append(TopicPlan(
            name=name, msgtype=msgtype,
            reliable=first is None or first.reliability != QosReliability.BEST_EFFORT,
            transient_local=latched, depth=depth, count=counts.get(name, 0)))
    return plans


class Pacer:
    """Maps recorded times to wall times: message at bag time ``t`` is due at
    ``wall_start + (t - bag_start) / rate``."""

    def __init__(self, rate: float, bag_start_ns: int, wall_start: float) -> None:
        if not rate > 0.0:
            raise ValueError(f"rate must be > 0 (got {rate})")
        self.rate = float(rate)
        self.bag_start_ns = int(bag_start_ns)
        self.wall_start = float(wall_start)

    def due(self, timestamp_ns: int) -> float:
        """Wall time (same clock as ``wall_start``) at which a message is due."""
        return self.wall_start + (timestamp_ns - self.bag_start_ns) * 1e-9 / self.rate

    def bag_time_ns(self, wall: float) -> int:
        """The bag time that corresponds to ``wall`` (for /clock while waiting)."""
        return self.bag_start_ns + int(max(0.0, wall - self.wall_start) * self.rate * 1e9)


LIVE_CHECK_S = 1.0
"""Least time replay watches the graph for live publishers of its topics before the first
message (discovery of the graph's participants takes a fraction of this)."""


def live_publishers_error(live: dict[str, list[str]], domain_id: str) -> str:
    """The one-line refusal of a replay whose topics have live publishers (``{topic: [node,
    ...]}``): recorded poses fed into a running graph make its goals act on the past."""
    named = "; ".join(f"{topic} ({', '.join(sorted(set(nodes)))})" for topic, nodes in sorted(live.items()))
    return (f"topics of the bag already have live publishers on ROS_DOMAIN_ID={domain_id}: {named}; "
            "replaying would feed the running nodes recorded data: replay on a fresh domain "
            "(ROS_DOMAIN_ID=N scripts/replay ...) or pass --into-live-graph to replay anyway")
