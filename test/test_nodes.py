"""planner_node and sim_node in one in-process executor (launch-free; issue 5's acceptance list).

The planner runs with a small m and a short trajectory_duration, so that a plan-and-execute cycle
takes about a second; the simulator's steps (SIM_RATE) land on the plan's time nodes. Paper
example 6.1 (lengths in m, note 10): y(0) = L (0.04, 0.06, 0.05), theta (0.5, 3.64, 3.84) (the
simulator's default), r_tar = (-0.04, 0, 0.10) m.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from conftest import WAIT_TIMEOUT
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from ctcr_planner.model import load_robot, shared_model
from ctcr_planner.model.joints import (clamp_joints, controls_to_joints, joint_names,
                                       joints_to_controls, order_by_name)
from ctcr_planner.demo import resolve_example
from ctcr_planner.msg import ExecutionStatus, PlanProgress, PlanRequest, PlanResult
from ctcr_planner.nodes import plan_messages
from ctcr_planner.nodes.common import resolve_robot_file
from ctcr_planner.nodes.planner_node import PlannerNode
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS, SimNode

# Paper section 6.1 (lengths in m, note 10): y_FTL = L (0.04, 0.06, 0.05), theta (0.5, 0.5 + pi, 0.5 + pi).
PAPER_REFERENCE_CONTROLS = [0.04, 0.06, 0.05, 0.5, 0.5 + np.pi, 0.5 + np.pi]
from ctcr_planner.nodes.topics import COMPUTE_PLAN_SERVICE, QOS
from ctcr_planner.ocp import Planner
from ctcr_planner.ocp.examples import load_example
from ctcr_planner.srv import ComputePlan

FRAME = "ctcr_base"
TARGET_6_1 = np.array([-0.04, 0.0, 0.10])
N_TUBES = 3
INTERVALS = 5
DURATION = 0.5          # s, trajectory_duration
SIM_RATE = 100.0        # Hz: 10 steps per interval (500 Hz cost 30 % more CPU, same results)
INTEGRATION_TOLERANCE = 1e-9          # joint units (m, rad)
TIP_TOLERANCE = 1e-4                  # m, on top of the planned tip error (FK discretisations differ)
SOLVE_TIMEOUT = 60.0                  # s, NLP build + solve on a loaded machine

OUTPUTS = {"plan_result": PlanResult, "plan_progress": PlanProgress,
           "planned_trajectory": JointTrajectory, "planned_backbone": MarkerArray,
           "execution_status": ExecutionStatus, "tip_pose": PoseStamped, "joint_states": JointState}
INPUTS = {"target_pose": PoseStamped, "target_path": Path, "plan_request": PlanRequest,
          "planned_trajectory": JointTrajectory}


def test_joint_convention_round_trip_names_and_limits():
    robot = load_robot(resolve_robot_file("robots/table1.yaml"))
    y = np.array(PAPER_INITIAL_CONTROLS)
    joints = controls_to_joints(y, N_TUBES)
    np.testing.assert_allclose(joints, [0.15, 0.11, 0.05, 0.5, 3.64, 3.84])   # l_k = L_k + ... + L_N
    np.testing.assert_allclose(joints_to_controls(joints, N_TUBES), y, atol=1e-15)
    names = joint_names(N_TUBES)
    assert names[0] == "tube1_extension" and names[N_TUBES] == "tube1_rotation"
    shuffled = names[::-1] + ["gripper"]
    np.testing.assert_array_equal(order_by_name(shuffled, list(joints[::-1]) + [9.0], N_TUBES), joints)
    with pytest.raises(ValueError, match="missing joints"):
        order_by_name(names[1:], joints[1:], N_TUBES)
    clamped, moved = clamp_joints(robot, [0.4, 0.05, 0.08, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(clamped[:N_TUBES], [0.33, 0.08, 0.08])   # l_1 <= 0.33, l_2 >= l_3
    assert moved == ["tube1_extension", "tube2_extension"]
    assert clamp_joints(robot, [0.33 + 1e-10, 0.11, 0.05, 0, 0, 0])[1] == []   # solver tolerance


class Graph:
    """planner_node (and optionally sim_node) plus a user node that records every output."""

    def __init__(self, ros, planner=(), sim=True, sim_params=(), sim_class=None):
        self.ros = ros
        # A time limit no load reaches: the outcome must not depend on the machine's speed (with
        # 3 s, a loaded machine got the straight-line fallback instead of an optimum).
        defaults = [Parameter("intervals", value=INTERVALS),
                    Parameter("trajectory_duration", value=DURATION),
                    Parameter("time_limit", value=SOLVE_TIMEOUT)]
        given = {parameter.name for parameter in planner}
        self.planner = ros.add(PlannerNode(context=ros.context, parameter_overrides=[
            *(p for p in defaults if p.name not in given), *planner]))
        self.sim = (ros.add((sim_class or SimNode)(context=ros.context, parameter_overrides=[
            Parameter("rate_hz", value=SIM_RATE), *sim_params])) if sim else None)
        self.user = ros.node("user")
        self.received = defaultdict(list)
        for topic, msg_type in OUTPUTS.items():
            self.user.create_subscription(msg_type, topic, self.received[topic].append, QOS[topic])
        self.publishers = {topic: self.user.create_publisher(msg_type, topic, QOS[topic])
                           for topic, msg_type in INPUTS.items()}

    def publish(self, topic: str, msg) -> None:
        publisher = self.publishers[topic]
        assert self.ros.wait_for_subscribers(publisher), f"nobody subscribes {topic}"
        publisher.publish(msg)

    def wait_for_joint_state(self) -> None:
        assert self.ros.spin_until(lambda: self.planner._joint_controls is not None), \
            "planner got no joint_states"

    def next_result(self, timeout: float = SOLVE_TIMEOUT) -> PlanResult:
        """The next PlanResult after those already taken (pops it)."""
        results = self.received["plan_result"]
        taken = self._taken = getattr(self, "_taken", 0)
        assert self.ros.spin_until(lambda: len(results) > taken, timeout), "no PlanResult"
        self._taken += 1
        return results[taken]

    def latest(self, topic: str, timeout: float = WAIT_TIMEOUT):
        """The last message received on ``topic`` (waits for one)."""
        assert self.ros.spin_until(lambda: self.received[topic], timeout), f"nothing on {topic}"
        return self.received[topic][-1]

    def after_now(self, topic: str, timeout: float = WAIT_TIMEOUT):
        """A message on ``topic`` published after the ones queued now (two more, to be sure)."""
        messages = self.received[topic]
        count = len(messages)
        assert self.ros.spin_until(lambda: len(messages) > count + 1, timeout), f"nothing on {topic}"
        return messages[-1]

    def wait_for_state(self, state: int, timeout: float = WAIT_TIMEOUT) -> ExecutionStatus:
        statuses = self.received["execution_status"]
        assert self.ros.spin_until(lambda: statuses and statuses[-1].state == state, timeout), \
            f"execution_status never {state}: {[(s.state, s.message) for s in statuses]}"
        return statuses[-1]


def pose(position, frame=FRAME) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in position)
    return msg


def plan_request_6_1(request_id: str, intervals: int = INTERVALS, **fields) -> PlanRequest:
    """Paper 6.1 as a PlanRequest (the paper's penalty M1), initial controls given (independent of
    any joint state)."""
    values = dict(lambda0=400.0, lambda2=50.0, lambda3=5.0, length_unit=0.1,
                  position_tolerance=0.01, initial_controls=PAPER_INITIAL_CONTROLS,
                  reference_controls=PAPER_REFERENCE_CONTROLS,
                  terminal_mode=PlanRequest.TERMINAL_PENALTY)
    request = PlanRequest(request_id=request_id, intervals=intervals, **{**values, **fields})
    request.header.frame_id = FRAME
    request.target_position.x, request.target_position.z = TARGET_6_1[0], TARGET_6_1[2]
    return request


def final_controls(result: PlanResult) -> np.ndarray:
    last = result.points[-1]
    return np.concatenate([last.segment_lengths, last.rotations])


def test_target_pose_is_planned_executed_and_reached(ros):
    graph = Graph(ros)
    graph.wait_for_joint_state()
    graph.publish("target_pose", pose(TARGET_6_1))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert result.request_id and result.n_tubes == N_TUBES and len(result.points) == INTERVALS + 1
    ros.spin_for(0.1)
    progress = [p for p in graph.received["plan_progress"] if p.request_id == result.request_id]
    assert [p.iteration for p in progress] == list(range(result.iterations + 1)), result.message
    assert progress[-1].objective == pytest.approx(result.objective, rel=1e-6)
    np.testing.assert_allclose(np.concatenate([result.points[0].segment_lengths,
                                               result.points[0].rotations]),
                               PAPER_INITIAL_CONTROLS, atol=1e-12)

    trajectory = graph.latest("planned_trajectory")
    assert trajectory.joint_names == joint_names(N_TUBES)
    times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in trajectory.points]
    np.testing.assert_allclose(times, np.linspace(0, DURATION, INTERVALS + 1), atol=1e-9)
    np.testing.assert_allclose(trajectory.points[-1].positions,
                               controls_to_joints(final_controls(result), N_TUBES), atol=1e-12)
    check_plan_markers(graph.latest("planned_backbone"), INTERVALS + 1)

    done = graph.wait_for_state(ExecutionStatus.STATE_SUCCEEDED)
    assert not done.clamped and done.progress == 1.0
    final_joints = np.array(graph.after_now("joint_states").position)
    np.testing.assert_allclose(final_joints, controls_to_joints(final_controls(result), N_TUBES),
                               atol=INTEGRATION_TOLERANCE, rtol=0)
    tip = graph.after_now("tip_pose").pose.position
    tip_error = np.linalg.norm(np.array([tip.x, tip.y, tip.z]) - TARGET_6_1)
    assert tip_error <= result.tip_position_error + TIP_TOLERANCE
    assert 0 < result.tip_position_error < 0.01


class RecordingSim(SimNode):
    """sim_node that records (elapsed trajectory time, joint state) after every integration step."""

    def __init__(self, **kwargs):
        self.steps = []
        super().__init__(**kwargs)

    def _integrate(self) -> None:
        execution = self.execution
        super()._integrate()
        if execution is not None:
            self.steps.append((execution.elapsed, self.joints.copy()))


def test_the_sim_passes_through_every_planned_point(ros):
    """The trajectory carries at t_k the rate of the interval starting there (0 at the end) and
    the sim holds it until the next point, so the executed joint state equals the planned y(t_k)
    at every node, interior ones included (with node-averaged rates, interpolated linearly, the
    interior nodes were off by millimetres for lambda2 = 200)."""
    graph = Graph(ros, sim_class=RecordingSim)
    graph.publish("plan_request", plan_request_6_1("through-nodes", lambda2=200.0))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    planned = np.array([controls_to_joints(np.concatenate([p.segment_lengths, p.rotations]), N_TUBES)
                        for p in result.points])
    trajectory = graph.latest("planned_trajectory")
    velocities = np.array([p.velocities for p in trajectory.points])
    np.testing.assert_array_equal(velocities[-1], 0.0)
    intervals = np.diff(planned, axis=0) / (DURATION / INTERVALS)   # the constant interval rates
    np.testing.assert_allclose(velocities[:-1], intervals, atol=1e-9, rtol=0)
    assert np.abs(np.diff(intervals, axis=0)).max() > 1e-3, "rates constant: the test shows nothing"

    graph.wait_for_state(ExecutionStatus.STATE_SUCCEEDED)
    # The sim integrates to the clock (its steps fall anywhere in the intervals; a loaded machine
    # delays some): every step's state must be on the planned piecewise-linear y(t), which passes
    # through the nodes; the last step lands on the end.
    nodes = np.linspace(0.0, DURATION, INTERVALS + 1)
    for elapsed, joints in graph.sim.steps:
        expected = [np.interp(elapsed, nodes, planned[:, j]) for j in range(planned.shape[1])]
        np.testing.assert_allclose(joints, expected, atol=INTEGRATION_TOLERANCE, rtol=0,
                                   err_msg=f"t = {elapsed}")
    assert len(graph.sim.steps) > INTERVALS and graph.sim.steps[-1][0] == DURATION


# The README's QoS of the planner's latched outputs, written out here (not nodes/topics.QOS).
LATE_JOINER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
PLAN_OUTPUTS = {"planned_trajectory": JointTrajectory, "planned_backbone": MarkerArray,
                "plan_result": PlanResult}


def header_of(msg):
    return msg.markers[0].header if isinstance(msg, MarkerArray) else msg.header


def test_a_late_joiner_gets_the_plan_whose_result_was_sent_after_it(ros):
    """A node that subscribes (reliable, transient_local) after a plan went out gets its
    trajectory, markers and PlanResult, the same plan (header stamp); the PlanResult was sent
    after the trajectory and the markers it announces (their send times). Its points carry the
    node rates v(t_k): the central differences (y_{k+1} - y_{k-1}) / (t_{k+1} - t_{k-1}) of its
    controls inside, one-sided at t_0 and t_m (README)."""
    graph = Graph(ros, sim=False)
    graph.publish("plan_request", plan_request_6_1("announced", lambda2=200.0))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    late, received = ros.node("late_joiner"), {}
    for topic, msg_type in PLAN_OUTPUTS.items():
        late.create_subscription(msg_type, topic,
                                 lambda msg, info, topic=topic: received.setdefault(topic, (msg, info)),
                                 LATE_JOINER_QOS)
    assert ros.spin_until(lambda: len(received) == len(PLAN_OUTPUTS)), sorted(received)
    assert {(stamp.sec, stamp.nanosec) for stamp in (header_of(msg).stamp for msg, _ in
                                                      received.values())} == \
        {(result.header.stamp.sec, result.header.stamp.nanosec)}
    sent = {topic: info["source_timestamp"] for topic, (_, info) in received.items()}
    assert sent["plan_result"] > max(sent["planned_trajectory"], sent["planned_backbone"]), sent

    t = np.array([p.t for p in result.points])
    y = np.array([[*p.segment_lengths, *p.rotations] for p in result.points])
    rates = np.array([[*p.segment_length_rates, *p.rotation_rates] for p in result.points])
    assert np.abs(np.diff(y, 2, axis=0)).max() > 1e-4, "y(t) linear: the rates show nothing"
    np.testing.assert_allclose(rates[1:-1], (y[2:] - y[:-2]) / (t[2:] - t[:-2])[:, None],
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(rates[[0, -1]], [(y[1] - y[0]) / (t[1] - t[0]),
                                                (y[-1] - y[-2]) / (t[-1] - t[-2])], rtol=0, atol=1e-8)


def check_plan_markers(markers: MarkerArray, nodes: int) -> None:
    """DELETEALL first; backbone sections coloured by tube count; tip trace through every node."""
    assert markers.markers[0].action == Marker.DELETEALL
    by_ns = defaultdict(list)
    for marker in markers.markers[1:]:
        assert marker.header.frame_id == FRAME
        by_ns[marker.ns].append(marker)
    assert set(by_ns) == {"backbone", "tip_trace", "target"}
    colours = {0: (0, 0, 0), 1: (0.85, 0.1, 0.1), 2: (0.1, 0.2, 0.9)}   # by 3 - tubes in section
    for marker in by_ns["backbone"]:
        tubes = marker.id % N_TUBES + 1
        assert (marker.color.r, marker.color.g, marker.color.b) == pytest.approx(colours[3 - tubes])
    assert {m.id // N_TUBES for m in by_ns["backbone"]} == set(range(nodes))
    assert len(by_ns["tip_trace"][0].points) == nodes
    assert by_ns["target"][0].pose.position.x == pytest.approx(TARGET_6_1[0])


def test_quaternion_with_z_axis_inverts_z_axis():
    for n in ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.6, 0.0, 0.8], [-0.48, 0.6, -0.64]):
        q = plan_messages.quaternion_with_z_axis(n)
        np.testing.assert_allclose(plan_messages.z_axis("q", q), n, atol=1e-12)


def straight_path(start, end, poses: int = 10, tangent=(0.0, 0.0, 1.0)) -> Path:
    """Poses evenly spaced from start to end, each with the z axis ``tangent``."""
    path = Path()
    path.header.frame_id = FRAME
    orientation = plan_messages.quaternion_with_z_axis(tangent)
    for s in np.linspace(0.0, 1.0, poses):
        stamped = pose((1 - s) * np.asarray(start) + s * np.asarray(end))
        stamped.pose.orientation = orientation
        path.poses.append(stamped)
    return path


def test_target_path_gives_a_path_tracking_plan(ros):
    """6.2-like: the tip follows the straight line from its initial point to r_tar."""
    robot = load_robot(resolve_robot_file("robots/table1.yaml"))
    start = shared_model(robot).solve(PAPER_INITIAL_CONTROLS)
    end = np.array([-0.001, 0.012, 0.078])
    graph = Graph(ros, planner=[Parameter("lambda0", value=5.0), Parameter("lambda2", value=0.0),
                                Parameter("lambda_orientation", value=0.1),
                                Parameter("terminal_mode", value="penalty"),
                                Parameter("position_tolerance", value=0.01)])   # 6.2's: 1 cm
    graph.wait_for_joint_state()
    path = straight_path(start.tip_position, end, tangent=start.tip_tangent)
    graph.publish("target_path", path)
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert result.tip_tangent_error < 0.1     # rad: the tangent term of J1 holds the direction
    # The planned tip trace stays near the requested line (it is the J1 term that keeps it there).
    markers = {m.ns: m for m in graph.latest("planned_backbone").markers}
    trace = np.array([[p.x, p.y, p.z] for p in markers["tip_trace"].points])
    line = np.array([[p.x, p.y, p.z] for p in markers["path"].points])
    nodes = start.tip_position + np.linspace(0, 1, INTERVALS + 1)[:, None] * (end - start.tip_position)
    assert np.linalg.norm(trace - nodes, axis=1).max() < 0.01   # without J1: 19 mm
    assert len(line) == len(path.poses)


def test_path_orientations_are_read_only_with_an_orientation_weight(ros):
    """target_path: the poses' z axes are path tangents iff lambda_orientation > 0; with 0 the
    path is position only and its orientations (here not even unit quaternions) are not read."""
    graph = Graph(ros, planner=[Parameter("lambda2", value=0.0)])
    graph.wait_for_joint_state()
    path = straight_path(shared_model(graph.planner.robot).solve(PAPER_INITIAL_CONTROLS)
                         .tip_position, [-0.001, 0.012, 0.078], poses=4)
    for stamped in path.poses:
        stamped.pose.orientation = Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)
    graph.publish("target_path", path)
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert graph.planner.set_parameters([Parameter("lambda_orientation", value=0.1)])[0].successful
    graph.publish("target_path", path)
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_INVALID_REQUEST
    assert "path pose 0 orientation" in result.message


def test_zero_length_unit_is_the_planner_parameter(ros):
    """PlanRequest.length_unit = 0 takes the planner's length_unit (0.1 m here), not 1 m."""
    graph = Graph(ros, sim=False, planner=[Parameter("length_unit", value=0.1)])
    results = {}
    for request_id, unit in (("explicit", 0.1), ("default", 0.0)):
        graph.publish("plan_request", plan_request_6_1(request_id, length_unit=unit))
        results[request_id] = graph.next_result()
        assert results[request_id].status == PlanResult.STATUS_SUCCEEDED, results[request_id].message
    assert results["default"].objective == pytest.approx(results["explicit"].objective, rel=1e-9)


EXAMPLES = ("6_1_ftl_deviation", "6_2_straight_line", "6_3_reorient")
EXAMPLE_INTERVALS = 4


def test_the_node_solves_an_example_like_planner_solve(ros):
    """The main job's PlanRequest of paper examples 6.1-6.3, planned by the node, gives what
    ``Planner.solve`` (the plan verb) gives for the example's problem (6.3: a path without
    tangents, so no tangent term in J1)."""
    examples = [load_example(resolve_example(name), [f"intervals={EXAMPLE_INTERVALS}"])
                for name in EXAMPLES]
    graph = Graph(ros, sim=False, planner=[Parameter("intervals", value=EXAMPLE_INTERVALS)])
    direct = Planner(examples[0].robot, intervals=EXAMPLE_INTERVALS)
    for example in examples:
        graph.publish("plan_request", plan_messages.request_from_problem(
            example.problem, EXAMPLE_INTERVALS, FRAME))
        by_node = graph.next_result()
        expected = direct.solve(example.problem)
        assert by_node.request_id == example.name and by_node.status == int(expected.status), \
            (example.name, by_node.message)
        assert by_node.objective == pytest.approx(expected.objective, rel=1e-6), example.name
        assert by_node.j1 == pytest.approx(expected.J1, rel=1e-6, abs=1e-9), example.name
        np.testing.assert_allclose(final_controls(by_node), expected.controls[-1], atol=1e-6,
                                   err_msg=example.name)


def test_the_default_solver_is_built_at_start_up_and_reused(ros):
    """The worker builds the solver of (intervals, volume_measure) before any request; the first
    request of that configuration reuses it (no second build)."""
    graph = Graph(ros, sim=False)
    assert ros.spin_until(graph.planner.solver_ready.is_set, SOLVE_TIMEOUT), "solver never ready"
    planner = graph.planner._planners[INTERVALS]
    assert planner.build_count == 1
    graph.publish("plan_request", plan_request_6_1("first", terminal_mode=PlanRequest.TERMINAL_DEFAULT))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert planner.build_count == 1 and list(graph.planner._planners) == [INTERVALS]


def test_the_solver_cache_keeps_the_default_and_the_last_m(ros):
    """One Planner per m holds NLPs of tens of MB: only the default m's and the last used stay."""
    graph = Graph(ros, sim=False)
    node = graph.planner
    assert ros.spin_until(node.solver_ready.is_set, SOLVE_TIMEOUT), "solver never ready"
    default = node._planners[INTERVALS]
    for m in (2, 3, 4):
        last = node._planner(m)
        assert node._planners == {INTERVALS: default, m: last}
    assert node._planner(4) is last            # reused while it is the last one
    assert node._planner(INTERVALS) is default and node._planners == {INTERVALS: default}


def test_outputs_use_the_frame_the_request_was_validated_in(ros):
    """frame_id changed while a request is being solved: its result, trajectory and markers keep
    the frame it was validated in (the worker must not read the parameter again)."""
    import threading

    graph = Graph(ros, sim=False)
    node = graph.planner
    gate = threading.Event()
    solve = node._solve
    node._solve = lambda job: (gate.wait(SOLVE_TIMEOUT), solve(job))[1]   # hold the worker
    graph.publish("plan_request", plan_request_6_1("framed"))
    assert ros.spin_until(lambda: node._running is not None, SOLVE_TIMEOUT), "never solving"
    assert node.set_parameters([Parameter("frame_id", value="elsewhere")])[0].successful
    gate.set()
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert result.header.frame_id == FRAME
    assert graph.latest("planned_trajectory").header.frame_id == FRAME
    assert {m.header.frame_id for m in graph.latest("planned_backbone").markers} == {FRAME}
    late = plan_request_6_1("late")   # validated against the new frame now
    graph.publish("plan_request", late)
    rejected = graph.next_result()
    assert rejected.status == PlanResult.STATUS_INVALID_REQUEST
    assert rejected.header.frame_id == "elsewhere" and "elsewhere" in rejected.message


def test_reference_validation_does_not_build_a_curve(ros, monkeypatch):
    """A reference_controls change is checked with check_follow_the_leader alone (no
    FollowTheLeaderCurve with its CasADi function per parameter change)."""
    from ctcr_planner.model import ftl

    graph = Graph(ros, sim=False)

    def no_curve(*_args, **_kwargs):
        raise AssertionError("a FollowTheLeaderCurve was built to validate a reference")

    monkeypatch.setattr(ftl.FollowTheLeaderCurve, "__init__", no_curve)
    good = [0.04, 0.06, 0.05, 0.5, 0.5 + np.pi, 0.5 + np.pi]
    outcome = graph.planner.set_parameters([Parameter("reference_controls", value=good)])[0]
    assert outcome.successful, outcome.reason
    bad = graph.planner.set_parameters([Parameter("reference_controls",
                                                  value=[0.04, 0.06, 0.05, 0.5, 3.64, 3.84])])[0]
    assert not bad.successful and "follow-the-leader" in bad.reason


def test_service_gives_the_same_answer_as_the_topic(ros_any_executor):
    ros = ros_any_executor
    graph = Graph(ros, sim=False)
    graph.publish("plan_request", plan_request_6_1("by-topic"))
    by_topic = graph.next_result()
    client = graph.user.create_client(ComputePlan, COMPUTE_PLAN_SERVICE)
    assert ros.spin_until(client.service_is_ready)
    future = client.call_async(ComputePlan.Request(request=plan_request_6_1("by-service")))
    assert ros.spin_until(future.done, SOLVE_TIMEOUT), "no service response"
    by_service = future.result().result
    assert (by_topic.request_id, by_service.request_id) == ("by-topic", "by-service")
    assert by_topic.status == by_service.status == PlanResult.STATUS_SUCCEEDED
    assert by_service.objective == pytest.approx(by_topic.objective, rel=1e-9)
    np.testing.assert_allclose([final_controls(by_service)], [final_controls(by_topic)], atol=1e-9)
    assert graph.next_result().request_id == "by-service"   # also published on plan_result


def bad_plan_inputs():
    """(topic, message, words expected in the INVALID_REQUEST message) for every bad input."""
    nan_request = plan_request_6_1("nan")
    nan_request.target_position.y = float("nan")
    inf_request = plan_request_6_1("inf")
    inf_request.lambda2 = float("inf")
    bad_mode = plan_request_6_1("mode", orientation_mode=7)
    bad_initial = plan_request_6_1("initial")
    bad_initial.initial_controls = [0.04, 0.06]
    pose_frame = plan_request_6_1("pose frame")
    pose_frame.path = straight_path([0.0, 0.0, 0.1], TARGET_6_1, poses=3)
    pose_frame.path.poses[1].header.frame_id = "world"
    out_of_range = [plan_request_6_1(name, **{name: value}) for name, value in (
        ("intervals", 500), ("time_limit", float("inf")), ("length_unit", 1e-300),
        ("position_tolerance", -0.01), ("time_limit", float("nan")))]
    return [
        ("target_pose", pose([float("nan"), 0.0, 0.1]), "nan"),
        ("target_pose", pose([float("inf"), 0.0, 0.1]), "inf"),
        ("target_pose", pose(TARGET_6_1, frame="world"), "frame"),
        ("target_path", Path(header=pose(TARGET_6_1).header), "empty"),
        ("plan_request", nan_request, "nan"),
        ("plan_request", inf_request, "inf"),
        ("plan_request", bad_mode, "orientation_mode"),
        ("plan_request", bad_initial, "initial_controls"),
        ("plan_request", pose_frame, "path pose 1: frame 'world'"),
        *[("plan_request", msg, f"{msg.request_id} must be in [") for msg in out_of_range],
    ]


def test_every_bad_input_gets_its_error_and_the_next_request_succeeds(ros):
    graph = Graph(ros, planner=[Parameter("orientation_mode", value="tangent")])
    graph.wait_for_joint_state()
    tilted = pose(TARGET_6_1)
    tilted.pose.orientation.w = 0.0
    for topic, msg, words in bad_plan_inputs() + [("target_pose", tilted, "unit quaternion")]:
        graph.publish(topic, msg)
        result = graph.next_result()
        assert result.status == PlanResult.STATUS_INVALID_REQUEST, (topic, result.message)
        assert words in result.message.lower(), (topic, result.message)
        assert not result.points
    assert not graph.received["planned_trajectory"]
    graph.publish("plan_request", plan_request_6_1("valid-after-bad"))
    result = graph.next_result()
    assert (result.request_id, result.status) == ("valid-after-bad", PlanResult.STATUS_SUCCEEDED)


def test_a_target_before_the_first_joint_state_waits_for_it_and_an_empty_frame_is_the_planners(ros):
    """MoveIt-like patience: a request that arrives before the robot's first state is planned
    from that state once it comes (within state_timeout); a newer one replaces it (PREEMPTED);
    an empty frame_id means the planner's frame; shutdown answers a waiting request CANCELLED."""
    graph = Graph(ros, sim=False, planner=[Parameter("state_timeout", value=30.0)])
    joint_pub = graph.user.create_publisher(JointState, "joint_states", QOS["joint_states"])
    graph.publish("target_pose", pose(TARGET_6_1))
    graph.publish("target_pose", pose(TARGET_6_1, frame=""))
    replaced = graph.next_result()
    assert replaced.status == PlanResult.STATUS_PREEMPTED, replaced.message
    assert "waiting for the first joint_states" in replaced.message
    ros.spin_for(0.3)
    assert len(graph.received["plan_result"]) == 1   # the newer one still waits
    start = np.array(PAPER_INITIAL_CONTROLS) + [0.0, 0.0, 0.005, 0.0, 0.0, 0.1]
    assert ros.wait_for_subscribers(joint_pub)
    joint_pub.publish(joint_state(start))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert result.header.frame_id == FRAME
    np.testing.assert_allclose(np.r_[result.points[0].segment_lengths, result.points[0].rotations],
                               start, atol=1e-12)


def test_a_request_waiting_for_the_first_state_is_cancelled_at_shutdown(ros):
    graph = Graph(ros, sim=False, planner=[Parameter("state_timeout", value=30.0)])
    graph.publish("target_pose", pose(TARGET_6_1))
    assert ros.spin_until(lambda: graph.planner._awaiting is not None)
    ros.executor.remove_node(graph.planner)
    graph.planner.destroy_node()
    ros.nodes.remove(graph.planner)
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_CANCELLED, result.message


def joint_state(controls, names=None) -> JointState:
    return JointState(name=names or joint_names(N_TUBES),
                      position=controls_to_joints(controls, N_TUBES).tolist())


def test_the_initial_condition_is_the_last_good_joint_state(ros):
    graph = Graph(ros, sim=False, planner=[Parameter("state_timeout", value=0.3),
                                           Parameter("state_max_age", value=0.0)])   # any age
    joint_pub = graph.user.create_publisher(JointState, "joint_states", QOS["joint_states"])
    assert ros.wait_for_subscribers(joint_pub)
    nan_state = joint_state(PAPER_INITIAL_CONTROLS)
    nan_state.position[0] = float("nan")
    for ignored in (nan_state, joint_state(PAPER_INITIAL_CONTROLS, names=["a", "b", "c", "d", "e", "f"])):
        joint_pub.publish(ignored)
    ros.spin_for(0.2)
    graph.publish("target_pose", pose(TARGET_6_1))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_INVALID_REQUEST
    assert "no joint_states within state_timeout" in result.message

    start = np.array(PAPER_INITIAL_CONTROLS) + [0.0, 0.0, 0.005, 0.0, 0.0, 0.1]
    joint_pub.publish(joint_state(start))
    assert ros.spin_until(lambda: graph.planner._joint_controls is not None)
    graph.publish("target_pose", pose(TARGET_6_1))
    assert_planned_from(graph.next_result(), start)


def assert_planned_from(result, start):
    """The result is SUCCEEDED and its trajectory starts at the controls ``start``."""
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    first = result.points[0]
    np.testing.assert_allclose(np.concatenate([first.segment_lengths, first.rotations]), start,
                               atol=1e-12)


def test_a_joint_state_older_than_state_max_age_is_not_planned_from(ros):
    """The state of a driver that stopped (a sim killed and restarting) is not used: a request
    waits for a newer state and is planned from it."""
    max_age = 0.2
    graph = Graph(ros, sim=False, planner=[Parameter("state_timeout", value=30.0),
                                           Parameter("state_max_age", value=max_age)])
    joint_pub = graph.user.create_publisher(JointState, "joint_states", QOS["joint_states"])
    assert ros.wait_for_subscribers(joint_pub)
    joint_pub.publish(joint_state(PAPER_INITIAL_CONTROLS))
    graph.wait_for_joint_state()
    ros.spin_for(1.5 * max_age)
    graph.publish("target_pose", pose(TARGET_6_1))
    assert ros.spin_until(lambda: graph.planner._awaiting is not None), \
        f"planned from the old state: {graph.received['plan_result']}"
    start = np.array(PAPER_INITIAL_CONTROLS) + [0.0, 0.0, 0.005, 0.0, 0.0, 0.1]
    joint_pub.publish(joint_state(start))
    assert_planned_from(graph.next_result(), start)


def test_a_solve_stopped_by_its_time_limit_gives_the_last_iterate_and_no_trajectory(ros):
    """How far a solve overshoots its limit is measured by bench/time_limit.py, not asserted."""
    graph = Graph(ros, sim=False)
    limit, intervals = 0.01, 20   # the parameter's minimum; this solve takes 25 times longer
    graph.publish("plan_request", plan_request_6_1("limited", intervals, lambda2=200.0,
                                                   time_limit=limit))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_TIME_LIMIT, result.message
    assert len(result.points) == intervals + 1     # the last iterate, but no trajectory
    ros.spin_for(0.2)
    assert not graph.received["planned_trajectory"]


def test_a_request_during_a_solve_preempts_it(ros):
    graph = Graph(ros, sim=False)
    progress = graph.received["plan_progress"]
    # A slow solve: many intervals and a strong volume weight (many IPOPT iterations).
    graph.publish("plan_request", plan_request_6_1("slow", intervals=60, lambda2=200.0))
    assert ros.spin_until(lambda: any(p.request_id == "slow" for p in progress), SOLVE_TIMEOUT)
    graph.publish("plan_request", plan_request_6_1("fast"))
    first, second = graph.next_result(), graph.next_result()
    assert (first.request_id, first.status) == ("slow", PlanResult.STATUS_PREEMPTED), first.message
    assert "fast" in first.message and not first.points
    assert (second.request_id, second.status) == ("fast", PlanResult.STATUS_SUCCEEDED), second.message
    ros.spin_for(0.2)
    assert len(graph.received["plan_result"]) == 2     # exactly one result per request


def test_parameters_are_validated_when_changed(ros):
    graph = Graph(ros, sim=False)
    planner = graph.planner
    cases = {
        "volume_measure": ("swept_volume", "one of"),
        "orientation_mode": ("sideways", "one of"),
        "intervals": (0, "range"),
        "lambda2": (-1.0, "range"),
        "frame_id": ("", "empty"),
        "reference_controls": ([0.04, 0.06, 0.05, 0.5, 3.64, 3.84], "follow-the-leader"),
        "robot_file": ("robots/two_tubes.yaml", "read-only"),
    }
    for name, (value, words) in cases.items():
        outcome = planner.set_parameters([Parameter(name, value=value)])[0]
        assert not outcome.successful and words in outcome.reason.lower(), (name, outcome.reason)
    assert planner.set_parameters([Parameter("volume_measure", value="swept_area")])[0].successful
    descriptor = planner.describe_parameter("lambda0")
    assert isinstance(descriptor, ParameterDescriptor) and descriptor.description
    assert descriptor.floating_point_range[0].to_value > 0


def bad_trajectories():
    """(trajectory, words expected in the rejection) for every malformed trajectory."""
    names = joint_names(N_TUBES)
    start = controls_to_joints(PAPER_INITIAL_CONTROLS, N_TUBES).tolist()

    def trajectory(points, joint_names_=names):
        return JointTrajectory(joint_names=joint_names_, points=[
            JointTrajectoryPoint(positions=p, velocities=v, time_from_start=t) for p, v, t in points])

    zero, one = Duration(sec=0), Duration(sec=1)
    rest = [0.0] * len(names)
    return [
        (trajectory([(start, rest, zero)], names[:-1] + ["elbow"]), "unknown joint"),
        (trajectory([]), "no points"),
        (trajectory([(start, rest, zero), (start, [float("nan")] + rest[1:], one)]), "nan"),
        (trajectory([(start, rest, one), (start, rest, zero)]), "increase"),
        (trajectory([(start, rest, Duration(sec=-1))]), ">= 0"),
        (trajectory([(start, rest[:2], zero)]), "values"),
        (trajectory([(start, [], zero)]), "velocities"),
    ]


def test_sim_rejects_bad_trajectories_and_then_executes_a_good_one(ros):
    graph = Graph(ros, sim=True)
    sim = graph.sim
    start = sim.joints.copy()
    graph.wait_for_state(ExecutionStatus.STATE_IDLE)
    for msg, words in bad_trajectories():
        count = len(graph.received["execution_status"])
        graph.publish("planned_trajectory", msg)
        assert ros.spin_until(lambda: len(graph.received["execution_status"]) > count)
        status = graph.received["execution_status"][-1]
        assert status.state == ExecutionStatus.STATE_REJECTED, status.message
        assert words in status.message.lower(), status.message
    np.testing.assert_array_equal(sim.joints, start)

    # A good one that drives tube 3 past its maximum length: executed, clamped and reported; its
    # last point (the start) is not reached, so it ends ABORTED, not SUCCEEDED.
    names = joint_names(N_TUBES)
    velocity = [0.0] * len(names)
    velocity[names.index("tube3_extension")] = 0.2     # m/s over 0.5 s: 0.05 -> 0.15 > 0.11 m
    good = JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=start.tolist(), velocities=velocity, time_from_start=Duration()),
        JointTrajectoryPoint(positions=start.tolist(), velocities=velocity,
                             time_from_start=Duration(nanosec=500_000_000))])
    graph.publish("planned_trajectory", good)
    done = graph.wait_for_state(ExecutionStatus.STATE_ABORTED)
    assert done.clamped and done.clamped_joints == ["tube3_extension"]
    assert sim.joints[names.index("tube3_extension")] == pytest.approx(0.11)
    assert sim.joints[names.index("tube2_extension")] == start[names.index("tube2_extension")]


def test_a_stop_signal_while_a_node_is_constructed_lets_it_finish_and_clean_up():
    """SIGINT while a node's constructor runs (the recorder creating its bag, say): run_node lets
    the construction complete, ends the spin loop at once and destroys the node; exit status 0."""
    import os
    import signal

    from rclpy.node import Node

    from ctcr_planner.nodes.common import run_node

    events = []

    class Starting(Node):
        def __init__(self):
            super().__init__("starting")
            os.kill(os.getpid(), signal.SIGINT)
            events.append("constructed")

        def destroy_node(self):
            events.append("destroyed")
            return super().destroy_node()

    before = signal.getsignal(signal.SIGINT)   # SIG_IGN if the suite was started in the background
    assert run_node(Starting, "usage", args=["starting"]) == 0
    assert events == ["constructed", "destroyed"]
    assert signal.getsignal(signal.SIGINT) is before   # restored
