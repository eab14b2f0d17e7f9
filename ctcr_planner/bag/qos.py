"""QoS profiles to and from the ``offered_qos_profiles`` YAML of rosbag2 (metadata version 9).

Keys in rosbag2's order, policies as lower-case names, durations as ``{sec, nsec}``. Reading also
accepts version 8's integer policies.
"""

from __future__ import annotations

import yaml
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

_POLICIES = {"history": HistoryPolicy, "reliability": ReliabilityPolicy,
             "durability": DurabilityPolicy, "liveliness": LivelinessPolicy}
MIN_REPLAY_DEPTH = 10


def _duration_dict(duration: Duration) -> dict:
    sec, nsec = divmod(duration.nanoseconds, 10**9)
    return {"sec": sec, "nsec": nsec}


def qos_to_dict(qos: QoSProfile) -> dict:
    """One QoS profile as rosbag2 v9 writes it."""
    return {
        "history": qos.history.name.lower(),
        "depth": qos.depth,
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": _duration_dict(qos.deadline),
        "lifespan": _duration_dict(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": _duration_dict(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": qos.avoid_ros_namespace_conventions,
    }


def dump_yaml(data) -> str:
    """YAML text as rosbag2 writes it (block style, keys in insertion order)."""
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


def qos_list_yaml(profiles: list[QoSProfile]) -> str:
    """The channel metadata string: a YAML list of profiles, no trailing newline."""
    return dump_yaml([qos_to_dict(q) for q in profiles]).rstrip("\n") if profiles else ""


def _policy(enum, value):
    if isinstance(value, int):
        return enum(value)
    return enum[str(value).upper()]


def replay_qos(offered) -> QoSProfile:
    """The publisher QoS for replaying a channel, from its recorded ``offered_qos_profiles``.

    ``offered`` is the YAML string of the channel metadata or an already parsed list. The first
    profile's reliability, durability and liveliness are kept; history becomes keep-last with a
    depth of at least ``MIN_REPLAY_DEPTH`` (remote publishers are recorded as unknown/0).
    """
    profiles = yaml.safe_load(offered) if isinstance(offered, str) else offered
    qos = QoSProfile(depth=MIN_REPLAY_DEPTH)
    if not profiles:
        return qos
    first = profiles[0]
    qos.depth = max(int(first.get("depth", 0)), MIN_REPLAY_DEPTH)
    for key in ("reliability", "durability", "liveliness"):
        if key in first:
            setattr(qos, key, _policy(_POLICIES[key], first[key]))
    return qos
