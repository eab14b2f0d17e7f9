"""The main job's ROS domain and discovery (ctcr_planner.demo.domain), with a stand-in node."""

from __future__ import annotations

import contextlib
from types import SimpleNamespace

import pytest

from ctcr_planner.demo import domain as dom
from ctcr_planner.demo.errors import DemoError


def test_foreign_nodes_are_any_other_name_and_a_second_node_of_ours():
    assert dom.foreign_nodes(["ctcr_demo", "recorder", "sim_node", "planner_node"]) == []
    assert dom.foreign_nodes(["ctcr_demo", "talker", "sim_node", "sim_node"]) == ["sim_node",
                                                                                  "talker"]


def test_the_nodes_environment_is_ours_with_the_domain_and_localhost_discovery():
    env = dom.child_env(42, {"PATH": "/bin", "ROS_LOCALHOST_ONLY": "1", "MPLBACKEND": "TkAgg"})
    assert env["ROS_DOMAIN_ID"] == "42" and env["PATH"] == "/bin"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "ROS_LOCALHOST_ONLY" not in env
    assert env["PYTHONUNBUFFERED"] == "1" and env["MPLBACKEND"] == "TkAgg"
    assert dom.FASTDDS_PROFILES_VARIABLE in env and "AMENT_PREFIX_PATH" in env


class FakeSession:
    """choose_domain's view of a RosSession: domains in ``busy`` show other nodes."""

    def __init__(self, busy):
        self.busy, self.log = busy, []

    def open(self, domain):
        self.domain = domain
        self.log.append(("open", domain))

    def close(self):
        self.log.append(("close", self.domain))

    def other_nodes(self, seconds):
        assert seconds == dom.DOMAIN_PROBE_TIME
        return ["/talker"] if self.domain in self.busy else []


def test_a_requested_domain_is_used_when_free_and_refused_when_busy():
    session = FakeSession(busy={5})
    domain, reservation = dom.choose_domain(session, 4, print)
    assert domain == 4 and isinstance(reservation, contextlib.ExitStack)
    assert session.log == [("open", 4)]   # left open
    with pytest.raises(DemoError, match=r"ROS domain 5 is in use on this machine by \['/talker'\]"):
        dom.choose_domain(session, 5, print)
    assert session.log[-2:] == [("open", 5), ("close", 5)]


def test_without_a_request_a_busy_domain_is_skipped(monkeypatch):
    offered = iter([7, 8])
    released = []

    def reserve(tried):
        stack = contextlib.ExitStack()
        domain = next(offered)
        stack.callback(released.append, domain)
        return domain, stack

    monkeypatch.setattr(dom, "reserve_random_domain", reserve)
    said = []
    session = FakeSession(busy={7})
    domain, reservation = dom.choose_domain(session, None, said.append)
    assert domain == 8 and released == [7]   # the busy one's reservation is given back
    assert said == ["ROS domain 7 is in use by ['/talker']: trying another"]
    reservation.close()
    assert released == [7, 8]


class FakeNode:
    """The graph queries of an rclpy node, answered from ``nodes``, ``publishers`` (topic ->
    count) and ``subscribers`` (topic -> node names)."""

    def __init__(self, nodes, publishers, subscribers):
        self.nodes, self.publishers, self.subscribers = nodes, publishers, subscribers

    def get_node_names_and_namespaces(self):
        return [(name, "/") for name in self.nodes]

    def count_publishers(self, topic):
        return self.publishers.get(topic.lstrip("/"), 0)

    def get_subscriptions_info_by_topic(self, topic):
        return [SimpleNamespace(node_name=n) for n in self.subscribers.get(topic.lstrip("/"), [])]


def ready_graph():
    """A graph in which everything the demo waits for is there."""
    nodes = ["ctcr_demo", "recorder", "sim_node", "planner_node"]
    publishers = {t: 1 for t in dom.REQUIRED_RECORDED_TOPICS}
    subscribers = {t: ["recorder"] for t in dom.REQUIRED_RECORDED_TOPICS}
    subscribers["plan_request"] = ["recorder", "planner_node"]
    subscribers["planned_trajectory"] = ["recorder", "sim_node", "ctcr_demo"]
    return nodes, publishers, subscribers


def session_on(node, on_domain=10.0):
    import time

    session = dom.RosSession()
    session.node, session.domain, session.joined_at = node, 3, time.monotonic() - on_domain
    return session


def endpoint(count):
    return SimpleNamespace(get_subscription_count=lambda: count, get_publisher_count=lambda: count)


def test_the_request_waits_for_every_node_subscription_and_a_full_announcement_period():
    nodes, publishers, subscribers = ready_graph()
    mine = {"plan_result": endpoint(1)}
    assert dom.missing_before_request(session_on(FakeNode(nodes, publishers, subscribers)),
                                      endpoint(2), mine) == []
    publishers["target_pose"] = 1   # a contract topic with a publisher must be recorded too
    subscribers["plan_request"] = ["recorder"]
    del publishers["joint_states"]
    missing = dom.missing_before_request(session_on(FakeNode(nodes, publishers, subscribers), 1.0),
                                         endpoint(1), {"plan_result": endpoint(0)})
    assert missing[:3] == ["planner subscribed to plan_request", "a publisher of joint_states",
                           "recorder subscribed to target_pose"]
    assert missing[3:5] == ["plan_request matched by planner and recorder",
                            "our plan_result subscription matched"]
    assert missing[5].endswith(" s more on domain 3 (any other node there announces itself "
                               "within one period)")
    assert len(missing) == 6


def test_a_foreign_node_on_the_domain_stops_the_wait():
    nodes, publishers, subscribers = ready_graph()
    with pytest.raises(DemoError, match=r"ROS domain 3 is in use on this machine by \['talker'\]"):
        dom.missing_before_request(session_on(FakeNode([*nodes, "talker"], publishers, subscribers)),
                                   endpoint(2), {})
