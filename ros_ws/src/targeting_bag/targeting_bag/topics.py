"""The QoS of recorded topics as rosbags records, and the recorder's topic entries (ROS-free).

The topics, their types and QoS kinds are the graph contract's
(:data:`targeting_core.contract.TOPICS`); the recorder subscribes with the QoS their
publishers offer and stores it as the topic's ``offered_qos_profiles``, which replay uses to
publish the topic again.
"""

from __future__ import annotations

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from targeting_core.contract import (
    ACTION_STATUS,
    QOS_KINDS,
    RELIABLE,
    SENSOR_DATA,
    TOPICS_BY_NAME,
    TRACKER_TOOL_POSE,
    TRANSIENT_LOCAL,
    TopicSpec,
)

_ZERO = QosTime(0, 0)
_INFINITE = QosTime(9223372036, 854775807)  # rmw's "infinite" duration as rosbag2 writes it


def rosbags_qos(kind: str) -> Qos:
    """The rosbags QoS record of a QoS kind (stored in the bag's metadata)."""
    if kind == SENSOR_DATA:
        return Qos(QosHistory.KEEP_LAST, 5, QosReliability.BEST_EFFORT, QosDurability.VOLATILE,
                   _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)
    if kind == RELIABLE:
        return Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE,
                   _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)
    if kind in (TRANSIENT_LOCAL, ACTION_STATUS):
        return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                   _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)
    raise ValueError(f"unknown QoS kind {kind!r} (one of {', '.join(QOS_KINDS)})")


def parse_topic_entry(entry: str) -> TopicSpec:
    """A topic from a ``topics`` parameter entry: ``/name`` (a topic of the graph contract, docs/design.md §2, or one of
    the targeting topics) or ``/name:pkg/msg/Type[:qos_kind]`` for any other topic.

    Raises ValueError with what is wrong."""
    parts = entry.strip().split(":")
    name = parts[0]
    if not name.startswith("/") or len(name) < 2 or " " in name:
        raise ValueError(f"topic {entry!r}: a topic name is absolute, e.g. {TRACKER_TOOL_POSE}")
    if len(parts) == 1:
        if name not in TOPICS_BY_NAME:
            raise ValueError(f"topic {name!r} has no known type: give it as {name}:pkg/msg/Type")
        return TOPICS_BY_NAME[name]
    msgtype = parts[1]
    pieces = msgtype.split("/")
    if len(pieces) != 3 or pieces[1] != "msg" or not all(pieces):
        raise ValueError(f"topic {entry!r}: type {msgtype!r} is not of the form pkg/msg/Type")
    known = TOPICS_BY_NAME.get(name)
    qos = parts[2] if len(parts) > 2 else (known.qos if known else RELIABLE)
    if qos not in QOS_KINDS or len(parts) > 3:
        raise ValueError(f"topic {entry!r}: QoS kind {qos!r} is not one of {', '.join(QOS_KINDS)}")
    return TopicSpec(name, msgtype, qos)
