"""The run's ROS domain and discovery: a private domain with localhost discovery, the demo's own
node on it, and the checks that nobody else is there and that our nodes have found each other.

A domain counts as free when discovery shows no other node within :data:`DOMAIN_PROBE_TIME`; it
is checked again until the request goes out, at least :data:`DOMAIN_SETTLE_TIME` after we joined
(:func:`missing_before_request`).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import random
import sys
import time
from collections.abc import Callable

from .errors import DemoError

FASTDDS_PROFILES_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"   # Fast DDS 2.x (Jazzy)
DEMO_NODE_NAME = "ctcr_demo"
# Node names, forced with a remap: the recorder's subscriptions are recognised by name, and any
# other node on the domain (or a second node of one of these names) is a foreign one.
NODE_NAMES = {"recorder_node": "recorder", "sim_node": "sim_node", "planner_node": "planner_node"}
RECORDER_NAME = NODE_NAMES["recorder_node"]
# Topics the recorder must have subscribed before the request goes out (the rest of the
# contract's topics too, as soon as they have a publisher).
REQUIRED_RECORDED_TOPICS = ("plan_request", "plan_progress", "plan_result", "planned_trajectory",
                            "execution_status", "joint_states")
CONTRACT_TOPICS = ("target_pose", "target_path", "plan_request", "plan_progress", "plan_result",
                   "planned_trajectory", "planned_backbone", "joint_states", "backbone", "tip_pose",
                   "execution_status")

DOMAIN_PROBE_TIME = 0.7   # [s] of discovery before a domain counts as free (localhost: < 0.1 s)
# [s] on the domain before the request goes out: Fast DDS participants announce themselves every
# 3 s, and a newcomer sometimes hears of one only then (measured: 1 probe in 8 took 3.1 s, the
# rest 0.2-0.6 s), so only after a full period are other nodes on the domain sure to have shown up.
DOMAIN_SETTLE_TIME = 3.3


def localhost_discovery(env):
    """Set ``env`` (a dict, or ``os.environ``) for nodes started together on one machine: discovery
    on localhost only (Jazzy's ROS_AUTOMATIC_DISCOVERY_RANGE; the older ROS_LOCALHOST_ONLY and
    static peers removed) and, unless the user chose one, the shipped Fast DDS profile
    (``config/fastdds_discovery.xml``: they find each other in about 1 s, not 3 s). Returns env."""
    from ctcr_planner.config import fastdds_discovery_profile

    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    env.setdefault(FASTDDS_PROFILES_VARIABLE, str(fastdds_discovery_profile()))
    return env


def child_env(domain: int, base: dict | None = None) -> dict:
    """The nodes' environment: ours (the venv's LD_LIBRARY_PATH and bootstrap guard stay
    together, recipe pitfall 10) plus the private domain and unbuffered output."""
    env = localhost_discovery(dict(os.environ if base is None else base))
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("MPLBACKEND", "Agg")
    return env


def reserve_random_domain(tried) -> tuple[int, contextlib.ExitStack]:
    """A ROS domain id in 1..100 (domain_coordinator's range), not in ``tried``, that no other
    process on this machine has reserved, tried in random order, and its reservation (ROS 2's
    domain_coordinator: TCP port 32768 + id is held until the returned stack is closed). The test
    runs reserve their ids the same way, so a demo never joins a domain a test's nodes are about
    to use, and two demos never pick one domain."""
    from domain_coordinator import domain_id as reserve_domain_id

    candidates = [d for d in range(1, 101) if d not in tried]
    order = itertools.cycle(random.sample(candidates, len(candidates)))  # its 100 tries: each once
    reservation = contextlib.ExitStack()
    try:
        domain = reservation.enter_context(reserve_domain_id(lambda: next(order)))
    except RuntimeError:
        raise DemoError(f"no free ROS domain found: 1..100 but {tried} are reserved") from None
    return domain, reservation


def foreign_nodes(names: list[str]) -> list[str]:
    """Of the node names seen on the domain, those that are not ours, and ours seen twice."""
    ours = {DEMO_NODE_NAME, *NODE_NAMES.values()}
    return sorted({n for n in names if n not in ours or names.count(n) > 1})


class RosSession:
    """The demo's own rclpy context, node and executor on one domain (:meth:`open`, :meth:`close`)."""

    def __init__(self, check_signal: Callable[[], None] = lambda: None):
        self.check_signal = check_signal
        self.context = None
        self.node = None
        self.executor = None
        self.domain: int | None = None
        self.joined_at = 0.0   # time.monotonic() when our node joined the domain

    def open(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        localhost_discovery(os.environ)   # read by rclpy.init
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO, args=[])
        self.node = rclpy.create_node(DEMO_NODE_NAME, context=self.context)
        self.domain = domain
        self.joined_at = time.monotonic()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def close(self) -> None:
        if self.node is not None:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            self.context.try_shutdown()
            self.context.destroy()
            self.context = None

    def spin_once(self, seconds: float) -> None:
        self.check_signal()
        self.executor.spin_once(timeout_sec=seconds)

    def other_nodes(self, seconds: float) -> list[str]:
        """Names of other nodes seen on the domain within ``seconds`` of discovery."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_once(0.05)
        return sorted(f"{ns.rstrip('/')}/{name}" for name, ns in
                      self.node.get_node_names_and_namespaces() if name != DEMO_NODE_NAME)

    def check_domain_is_ours(self) -> None:
        """DemoError if a node that is not ours shows up on the domain (discovery can take longer
        than the initial probe of :func:`choose_domain`)."""
        foreign = foreign_nodes([name for name, _ in self.node.get_node_names_and_namespaces()])
        if foreign:
            raise DemoError(f"ROS domain {self.domain} is in use on this machine by {foreign} "
                            "(other nodes, or a second set of ours): choose another --domain-id "
                            "(or leave it out)")

    def subscribers(self, topic: str) -> set[str]:
        return {info.node_name for info in self.node.get_subscriptions_info_by_topic("/" + topic)}


def choose_domain(session: RosSession, requested: int | None,
                  say: Callable[[str], None]) -> tuple[int, contextlib.ExitStack]:
    """A ROS domain without other nodes on this machine (localhost discovery): ``requested``
    (an error if it is busy) or one that :func:`reserve_random_domain` reserved for this run, and
    its reservation. Leaves ``session`` open on it."""
    tried = []
    for _attempt in range(1 if requested is not None else 8):
        if requested is None:
            domain, reservation = reserve_random_domain(tried)
        else:
            domain, reservation = requested, contextlib.ExitStack()
        tried.append(domain)
        session.open(domain)
        others = session.other_nodes(DOMAIN_PROBE_TIME)
        if not others:
            return domain, reservation
        session.close()
        reservation.close()
        if requested is not None:
            raise DemoError(f"ROS domain {domain} is in use on this machine by {others}: "
                            "choose another --domain-id (or leave it out)")
        say(f"ROS domain {domain} is in use by {others[:3]}: trying another")
    raise DemoError(f"no free ROS domain found (tried {tried})")


def missing_before_request(session: RosSession, request_publisher, subscriptions: dict) -> list[str]:
    """What is still missing before the request may be sent: planner, simulator and recorder
    subscribed, the publishers of the recorded topics up, our endpoints matched, and a full
    announcement period on the domain (DemoError if a foreign node showed up meanwhile)."""
    session.check_domain_is_ours()
    node = session.node
    missing = []
    others = {RECORDER_NAME, DEMO_NODE_NAME}
    if not session.subscribers("plan_request") - others:
        missing.append("planner subscribed to plan_request")
    if not session.subscribers("planned_trajectory") - others:
        missing.append("simulator subscribed to planned_trajectory")
    published = {t for t in CONTRACT_TOPICS if node.count_publishers("/" + t) > 0}
    for topic in REQUIRED_RECORDED_TOPICS:
        if topic not in published:
            missing.append(f"a publisher of {topic}")
    for topic in sorted(published | set(REQUIRED_RECORDED_TOPICS)):
        if RECORDER_NAME not in session.subscribers(topic):
            missing.append(f"recorder subscribed to {topic}")
    if request_publisher.get_subscription_count() < 2:
        missing.append("plan_request matched by planner and recorder")
    for topic, subscription in subscriptions.items():
        if subscription.get_publisher_count() < 1:
            missing.append(f"our {topic} subscription matched")
    on_domain = time.monotonic() - session.joined_at
    if on_domain < DOMAIN_SETTLE_TIME:
        missing.append(f"{DOMAIN_SETTLE_TIME - on_domain:.1f} s more on domain {session.domain} "
                       "(any other node there announces itself within one period)")
    return missing
