"""The package's own rosidl interfaces: real bindings, through DDS, values intact."""

import math
import os

import pytest
from geometry_msgs.msg import PoseStamped

from conftest import isolate_in_process_contexts, make_harness
from ctcr_planner.msg import ControlPoint, PlanProgress, PlanRequest, PlanResult, RecordingStatus
from ctcr_planner.action import Plan
from ctcr_planner.srv import ComputePlan


def sample_request() -> PlanRequest:
    request = PlanRequest(request_id="req-7", orientation_mode=PlanRequest.ORIENTATION_TANGENT)
    request.header.frame_id = "ctcr_base"
    request.target_position.x, request.target_position.y, request.target_position.z = -0.04, 0.0, 0.1
    request.target_tangent.z = 1.0
    for k in range(3):
        pose = PoseStamped()
        pose.pose.position.x = 0.01 * k
        pose.pose.orientation.w = 1.0
        request.path.poses.append(pose)
    request.lambda0, request.lambda2, request.lambda3, request.lambda_orientation = 400.0, 50.0, 5.0, 0.5
    request.volume_measure = PlanRequest.VOLUME_SWEPT_AREA
    request.intervals = 10
    request.initial_controls = [0.04, 0.06, 0.05, 0.5, 3.64, 3.84]
    request.cone_axis.z = 1.0
    request.cone_half_angle = math.radians(20.0)
    request.time_limit = 2.5
    return request


def sample_result() -> PlanResult:
    result = PlanResult(request_id="req-7", status=PlanResult.STATUS_UNREACHABLE, message="best reachable")
    result.objective, result.m1, result.j1, result.j2, result.j3 = 20.4, 0.01, 0.0, 0.05, 3.9
    result.tip_position_error, result.tip_tangent_error = 1.5e-3, 0.087
    result.iterations, result.solve_time, result.n_tubes = 17, 0.31, 3
    for k in range(11):
        t = k / 10
        result.points.append(ControlPoint(
            t=t, segment_lengths=[0.04, 0.06 - 0.01 * t, 0.05], rotations=[0.5, 3.64 + t, 3.84],
            segment_length_rates=[0.0, -0.01, 0.0], rotation_rates=[0.0, 1.0, 0.0]))
    return result


def sample_progress() -> PlanProgress:
    return PlanProgress(request_id="req-7", iteration=4, objective=21.5, constraint_violation=1e-7, elapsed=0.05)


def sample_recording_status() -> RecordingStatus:
    return RecordingStatus(bag="/tmp/run/bag", finished=True, topics=["/plan_result", "/joint_states"],
                           message_counts=[1, 2 ** 40], message_count=2 ** 40 + 1)


def assert_request_equal(got: PlanRequest, sent: PlanRequest):
    assert got.request_id == sent.request_id and got.header.frame_id == "ctcr_base"
    assert (got.target_position.x, got.target_position.z) == (-0.04, 0.1)
    assert got.orientation_mode == PlanRequest.ORIENTATION_TANGENT == 1
    assert [p.pose.position.x for p in got.path.poses] == [0.0, 0.01, 0.02]
    assert (got.lambda0, got.lambda2, got.lambda3, got.lambda_orientation) == (400.0, 50.0, 5.0, 0.5)
    assert got.volume_measure == PlanRequest.VOLUME_SWEPT_AREA == 1
    assert list(got.initial_controls) == [0.04, 0.06, 0.05, 0.5, 3.64, 3.84]
    assert list(got.reference_controls) == []
    assert got.cone_half_angle == pytest.approx(math.radians(20.0), abs=0) and got.time_limit == 2.5


def assert_result_equal(got: PlanResult, sent: PlanResult):
    assert got.status == PlanResult.STATUS_UNREACHABLE == 1 and got.message == "best reachable"
    assert (got.objective, got.m1, got.j2, got.j3) == (20.4, 0.01, 0.05, 3.9)
    assert (got.tip_position_error, got.tip_tangent_error, got.iterations, got.n_tubes) == (1.5e-3, 0.087, 17, 3)
    assert len(got.points) == 11
    for a, b in zip(got.points, sent.points):
        assert a.t == b.t
        assert list(a.segment_lengths) == list(b.segment_lengths)
        assert list(a.rotations) == list(b.rotations)
        assert list(a.segment_length_rates) == list(b.segment_length_rates)
        assert list(a.rotation_rates) == list(b.rotation_rates)


def test_status_constants_are_distinct():
    codes = [getattr(PlanResult, name) for name in dir(PlanResult) if name.startswith("STATUS_")]
    assert sorted(codes) == list(range(9))


@pytest.mark.parametrize("message_type,make,check", [
    (PlanRequest, sample_request, assert_request_equal),
    (PlanResult, sample_result, assert_result_equal),
    (PlanProgress, sample_progress, lambda got, sent: (got == sent) or pytest.fail(f"{got} != {sent}")),
    (RecordingStatus, sample_recording_status,
     lambda got, sent: (got == sent) or pytest.fail(f"{got} != {sent}")),
])
def test_custom_message_round_trip_between_two_nodes(ros_any_executor, message_type, make, check):
    ros = ros_any_executor
    talker, listener = ros.node("talker"), ros.node("listener")
    received = []
    listener.create_subscription(message_type, "chatter", received.append, 10)
    publisher = talker.create_publisher(message_type, "chatter", 10)
    assert ros.wait_for_subscribers(publisher)
    sent = make()
    publisher.publish(sent)
    assert ros.spin_until(lambda: received), f"no {message_type.__name__} received"
    assert received[0] is not sent
    check(received[0], sent)


def test_compute_plan_service_round_trip(ros):
    server, client_node = ros.node("server"), ros.node("client")
    seen = []

    def answer(request, response):
        seen.append(request.request)
        response.result = sample_result()
        response.result.request_id = request.request.request_id
        return response

    server.create_service(ComputePlan, "compute_plan", answer)
    client = client_node.create_client(ComputePlan, "compute_plan")
    assert ros.spin_until(client.service_is_ready)
    future = client.call_async(ComputePlan.Request(request=sample_request()))
    assert ros.spin_until(future.done)
    assert_request_equal(seen[0], sample_request())
    assert_result_equal(future.result().result, sample_result())


def test_plan_action_round_trip(ros):
    """The generated action: goal, feedback and result cross with their values (a minimal
    server that answers at once; the planner's server is test_plan_action.py's)."""
    from rclpy.action import ActionClient, ActionServer

    seen = []

    def execute(goal):
        seen.append(goal.request.request)
        goal.publish_feedback(Plan.Feedback(progress=sample_progress()))
        goal.succeed()
        return Plan.Result(result=sample_result())

    server = ActionServer(ros.node("server"), Plan, "plan", execute)
    client = ActionClient(ros.node("client"), Plan, "plan")
    try:
        assert ros.spin_until(client.server_is_ready)
        feedback = []
        sent = client.send_goal_async(Plan.Goal(request=sample_request()),
                                      feedback_callback=lambda m: feedback.append(m.feedback))
        assert ros.spin_until(sent.done) and sent.result().accepted
        result = sent.result().get_result_async()
        assert ros.spin_until(lambda: result.done() and feedback)
        assert_request_equal(seen[0], sample_request())
        assert feedback[0].progress == sample_progress()
        assert_result_equal(result.result().result.result, sample_result())
    finally:
        client.destroy()
        server.destroy()


def test_other_contexts_are_isolated(ros):
    """Discovery is off: a second context in the same process hears nothing of this one."""
    other = make_harness()
    try:
        received = []
        other.node("listener").create_subscription(PlanProgress, "chatter", received.append, 10)
        publisher = ros.node("talker").create_publisher(PlanProgress, "chatter", 10)
        for _ in range(20):
            publisher.publish(sample_progress())
            ros.spin_for(0.01)
            other.spin_for(0.01)
        assert received == []
    finally:
        other.close()


def test_in_process_isolation_overrides_the_users_discovery_settings():
    """A user's exported LOCALHOST range (or the old ROS_LOCALHOST_ONLY) must not reach the
    in-process contexts (test_other_contexts_are_isolated shows what that isolation means)."""
    environ = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOCALHOST_ONLY": "1",
               "ROS_STATIC_PEERS": "192.168.0.1"}
    isolate_in_process_contexts(environ)
    assert environ == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "ROS_STATIC_PEERS": "192.168.0.1"}
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "OFF"


def test_the_process_tests_domains_are_reserved_machine_wide(reserved_domains, ros_domain,
                                                            demo_domains):
    """Distinct valid ids, held for the session: a reservation by anyone else (another worker or
    run, any process) skips them, and their domain_coordinator ports cannot be bound."""
    import socket

    from domain_coordinator import domain_id
    from domain_coordinator.impl import PORT_BASE

    assert len(set(reserved_domains)) == len(reserved_domains) == 4
    assert all(1 <= d <= 100 for d in reserved_domains)
    assert [ros_domain, *demo_domains.block] == reserved_domains
    with domain_id() as another:
        assert another not in reserved_domains
    for domain in reserved_domains:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe, pytest.raises(OSError):
            probe.bind(("", PORT_BASE + domain))


def test_harness_teardown_leaks_no_threads():
    def thread_count():
        return len(os.listdir("/proc/self/task"))

    make_harness().close()  # first use loads libraries that start their own threads once
    before = thread_count()
    for _ in range(5):
        harness = make_harness()
        harness.node("a")
        harness.node("b")
        harness.spin_for(0.05)
        harness.close()
    assert thread_count() <= before
