"""sim_node under faulty input (issue 19, item 5): its state stays finite whatever it is sent, a
large trajectory is read without Python code per point, and SUCCEEDED means the last point was
reached. sim_node and a user node in one in-process executor (no planner)."""

from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

import ctcr_planner
from ctcr_planner.model.joints import controls_to_joints, joint_names
from ctcr_planner.msg import ExecutionStatus
from ctcr_planner.nodes import trajectory_input
from ctcr_planner.nodes.sim_node import (PAPER_INITIAL_CONTROLS, REACHED_TOLERANCE, Execution,
                                         SimNode, VelocityProfile)
from ctcr_planner.nodes.trajectory_input import (MAX_TRAVEL, TrajectoryRejected, check_trajectory,
                                                 parse_trajectory, parse_uniform_cdr)
from ctcr_planner.nodes.topics import EXECUTED_TRAJECTORY_QOS, QOS

N_TUBES = 3
NAMES = joint_names(N_TUBES)
START = controls_to_joints(PAPER_INITIAL_CONTROLS, N_TUBES)


def duration(t: float) -> Duration:
    sec = int(np.floor(t))
    return Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def trajectory(times, positions, velocities, names=NAMES) -> JointTrajectory:
    return JointTrajectory(joint_names=list(names), points=[
        JointTrajectoryPoint(positions=[float(c) for c in p], velocities=[float(c) for c in v],
                             time_from_start=duration(t))
        for t, p, v in zip(times, positions, velocities)])


def ramp(joint: str, rate: float, seconds: float, points: int = 2, start=START,
         consistent: bool = True) -> JointTrajectory:
    """``joint`` at ``rate`` for ``seconds`` from ``start``, positions consistent with the rates
    (zero-order hold; the last point's velocity 0), or all at ``start``."""
    times = np.linspace(0.0, seconds, points)
    velocity = np.zeros(len(NAMES))
    velocity[NAMES.index(joint)] = rate
    positions = start + times[:, None] * velocity if consistent else np.tile(start, (points, 1))
    velocities = np.tile(velocity, (points, 1))
    velocities[-1] = 0.0
    return trajectory(times, positions, velocities)


class Sim:
    """sim_node (100 Hz; more ``parameters`` if given) and a user node recording joint_states and
    execution_status."""

    def __init__(self, ros, parameters=()):
        self.ros = ros
        self.node = ros.add(SimNode(context=ros.context, parameter_overrides=[
            Parameter("rate_hz", value=100.0), *parameters]))
        self.user = ros.node("user")
        self.joint_states: list[JointState] = []
        self.statuses: list[ExecutionStatus] = []
        self.user.create_subscription(JointState, "joint_states", self.joint_states.append,
                                      QOS["joint_states"])
        self.user.create_subscription(ExecutionStatus, "execution_status", self.statuses.append,
                                      QOS["execution_status"])
        self.publisher = self.user.create_publisher(JointTrajectory, "planned_trajectory",
                                                    EXECUTED_TRAJECTORY_QOS)
        assert ros.wait_for_subscribers(self.publisher)
        assert ros.spin_until(lambda: self.statuses and self.joint_states)

    def send(self, msg, final=(ExecutionStatus.STATE_SUCCEEDED, ExecutionStatus.STATE_REJECTED,
                               ExecutionStatus.STATE_ABORTED)) -> ExecutionStatus:
        """Publish ``msg`` (a message or its serialisation) and wait for a final status."""
        count = len(self.statuses)
        self.publisher.publish(msg)
        assert self.ros.spin_until(lambda: any(s.state in final for s in self.statuses[count:])), \
            [(s.state, s.message) for s in self.statuses[count:]]
        return next(s for s in self.statuses[count:] if s.state in final)

    def next_joint_state(self) -> JointState:
        count = len(self.joint_states)
        assert self.ros.spin_until(lambda: len(self.joint_states) > count + 1)
        return self.joint_states[-1]


# ---- 1. the state stays finite ---------------------------------------------------------------------

@pytest.mark.parametrize("rate, seconds", [(1.7e308, 1.0), (1e308, 10.0), (1.7e308, 0.005),
                                           (2 * MAX_TRAVEL, 1.0)])
def test_an_overflowing_velocity_is_rejected_and_a_valid_trajectory_then_executes(ros, rate, seconds):
    """1.7e308 rad/s is finite, but its integral overflows (it made joint_states NaN for good):
    rejected with the joint named, the state unchanged and finite; a valid one then runs."""
    sim = Sim(ros)
    for joint in ("tube1_rotation", "tube2_extension"):
        status = sim.send(ramp(joint, rate, seconds, consistent=False))   # finite positions
        assert status.state == ExecutionStatus.STATE_REJECTED, status.message
        assert "finite range" in status.message and joint in status.message, status.message
        np.testing.assert_array_equal(sim.node.joints, START)
        state = sim.next_joint_state()
        assert np.all(np.isfinite(state.position)) and np.all(np.isfinite(state.velocity))
    good = ramp("tube1_rotation", 0.5, 0.2, points=3)
    status = sim.send(good)
    assert status.state == ExecutionStatus.STATE_SUCCEEDED, status.message
    np.testing.assert_allclose(sim.next_joint_state().position, good.points[-1].positions,
                               atol=1e-12)


def test_a_step_that_would_leave_the_finite_range_aborts_and_keeps_the_last_state(ros):
    """Behind the validation: an execution whose step is not finite (an infinite rate, put in
    place directly) ends ABORTED at its first step; the state and joint_states stay finite and
    unchanged; the sim goes on."""
    sim = Sim(ros)
    velocities = np.zeros((2, len(NAMES)))
    velocities[0, NAMES.index("tube1_rotation")] = np.inf
    profile = VelocityProfile(np.array([0.0, 1.0]), velocities)
    before = sim.node.joints.copy()
    count = len(sim.statuses)
    sim.node.execution = Execution(profile, sim.statuses[-1].trajectory_stamp, START)
    assert ros.spin_until(lambda: any(s.state == ExecutionStatus.STATE_ABORTED
                                      for s in sim.statuses[count:]))
    aborted = next(s for s in sim.statuses[count:] if s.state == ExecutionStatus.STATE_ABORTED)
    assert "finite range" in aborted.message, aborted.message
    assert sim.node.execution is None and np.all(np.isfinite(sim.node.joints))
    state = sim.next_joint_state()
    assert np.all(np.isfinite(state.position)) and np.all(np.isfinite(state.velocity))
    np.testing.assert_array_equal(sim.node.joints, before)
    assert sim.send(ramp("tube1_rotation", 0.5, 0.1)).state == ExecutionStatus.STATE_SUCCEEDED


# ---- 2. large trajectories ------------------------------------------------------------------------

def random_messages(seed: int = 0, count: int = 300):
    """Random JointTrajectory messages: uniform point sizes or not, any joint order, odd string
    lengths (every CDR alignment case), empty sequences, 0-7 points."""
    rng = random.Random(seed)
    for _ in range(count):
        msg = JointTrajectory(joint_names=rng.sample(NAMES, len(NAMES)))
        msg.header.frame_id = "f" * rng.randint(0, 9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randint(-9, 9), rng.randint(0, 999999999)
        uniform = rng.random() < 0.6
        sizes = [rng.choice([0, 6, rng.randint(0, 7)]) for _ in range(4)]
        for k in range(rng.randint(0, 7)):
            n = sizes if uniform else [rng.choice([0, 6, rng.randint(0, 7)]) for _ in range(4)]
            msg.points.append(JointTrajectoryPoint(
                positions=[rng.uniform(-1, 1) for _ in range(n[0])],
                velocities=[rng.uniform(-1, 1) for _ in range(n[1])],
                accelerations=[1.0] * n[2], effort=[2.0] * n[3],
                time_from_start=Duration(sec=k, nanosec=rng.randint(0, 999999999))))
        yield msg, uniform


def outcome(function, *args):
    try:
        return function(*args)
    except TrajectoryRejected as exc:
        return str(exc)


def test_the_serialised_reader_agrees_with_the_message_checks():
    """parse_trajectory (the sim's path: numpy on the serialised message, rclpy's deserialisation
    for points of different sizes) gives what check_trajectory gives for the message: the same
    arrays, or the same rejection; uniform points are read without deserialising."""
    fast = 0
    for msg, uniform in random_messages():
        data = serialize_message(msg)
        parsed = parse_uniform_cdr(data)
        if uniform:
            assert parsed is not None
            fast += bool(msg.points)
        if parsed is not None:
            stamp, names, times, positions, velocities = parsed
            assert stamp == msg.header.stamp and names == list(msg.joint_names)
            assert len(times) == len(msg.points)
            for k, point in enumerate(msg.points):
                assert times[k] == point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
                np.testing.assert_array_equal(positions[k], point.positions)
                np.testing.assert_array_equal(velocities[k], point.velocities)
        expected = outcome(check_trajectory, msg, N_TUBES)
        got = outcome(parse_trajectory, data, N_TUBES)
        if isinstance(expected, str):
            assert got == expected
        else:
            assert got[0] == msg.header.stamp
            for a, b in zip(got[1:], expected):
                np.testing.assert_array_equal(a, b)
    assert fast > 100


def package_lines(function, *args) -> int:
    """Lines of this package's Python code run by ``function(*args)`` (sys.settrace)."""
    root = str(Path(ctcr_planner.__file__).parent)
    count = 0

    def tracer(frame, event, _arg):
        nonlocal count
        if not frame.f_code.co_filename.startswith(root):
            return None
        if event == "line":
            count += 1
        return tracer

    sys.settrace(tracer)
    try:
        function(*args)
    finally:
        sys.settrace(None)
    return count


def slow_ramp(points: int) -> JointTrajectory:
    return ramp("tube1_rotation", 0.01, points * 1e-3, points=points)


def test_validation_runs_no_python_of_the_package_per_point(monkeypatch):
    """The 100,000-point trajectory stalled joint_states for 4.35 s: per-point Python (and
    rclpy's deserialisation, 2.6 s of it). The sim's path (the serialised message) and the
    message checks run as many lines of this package for 5,000 points as for 50, and the sim's
    path does not deserialise uniform points."""
    def no_deserialisation(*_args):
        raise AssertionError("uniform points deserialised by rclpy")

    monkeypatch.setattr(trajectory_input, "deserialize_message", no_deserialisation)
    small, large = slow_ramp(50), slow_ramp(5000)
    small_data, large_data = serialize_message(small), serialize_message(large)
    assert len(parse_trajectory(large_data, N_TUBES)[1]) == 5000
    assert package_lines(parse_trajectory, large_data, N_TUBES) \
        == package_lines(parse_trajectory, small_data, N_TUBES)
    assert package_lines(check_trajectory, large, N_TUBES) \
        == package_lines(check_trajectory, small, N_TUBES)


def test_joint_states_keep_coming_around_a_large_trajectory(ros):
    """A 20,000-point trajectory (1 s) is executed through its last point, and joint_states go
    on in order through its arrival (each one after the last, none skipped by the publisher)."""
    sim = Sim(ros)
    large = ramp("tube1_rotation", 0.3, 1.0, points=20_000)
    first = len(sim.joint_states)
    status = sim.send(serialize_message(large))
    assert status.state == ExecutionStatus.STATE_SUCCEEDED, status.message
    assert status.message.startswith("trajectory completed")
    executing = [s for s in sim.statuses if s.state == ExecutionStatus.STATE_EXECUTING]
    assert executing and executing[0].trajectory_stamp == large.header.stamp
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in sim.joint_states[first:]]
    assert len(stamps) >= 50 and all(b > a for a, b in zip(stamps, stamps[1:]))
    np.testing.assert_allclose(sim.next_joint_state().position, large.points[-1].positions,
                               atol=1e-9)


# ---- 3. SUCCEEDED means reached -------------------------------------------------------------------

def test_succeeded_only_when_the_last_point_is_reached(ros):
    """A clamp that leaves the last point 0.04 m away, or a trajectory that starts elsewhere,
    ends ABORTED naming the deviation, the joint and the cause; an exact one SUCCEEDED."""
    sim = Sim(ros)
    # tube 3 at 0.2 m/s for 0.5 s: 0.05 -> 0.15 m, past its maximum 0.11 m (clamped there)
    clamped = sim.send(ramp("tube3_extension", 0.2, 0.5, points=6))
    assert clamped.state == ExecutionStatus.STATE_ABORTED, clamped.message
    assert clamped.clamped and clamped.clamped_joints == ["tube3_extension"]
    assert "0.04 away" in clamped.message and "tube3_extension" in clamped.message
    assert "clamped" in clamped.message and clamped.progress == 1.0
    assert sim.node.joints[NAMES.index("tube3_extension")] == pytest.approx(0.11)

    # from a point 0.01 rad away from the current state: the rates run from here, ending 0.01 off
    here = sim.node.joints.copy()
    elsewhere = here.copy()
    elsewhere[NAMES.index("tube2_rotation")] += 0.01
    off = sim.send(ramp("tube1_rotation", 0.5, 0.2, start=elsewhere))
    assert off.state == ExecutionStatus.STATE_ABORTED and not off.clamped, off.message
    assert "tube2_rotation" in off.message and "did not start" in off.message, off.message

    exact = sim.send(ramp("tube1_rotation", 0.5, 0.2, start=sim.node.joints.copy()))
    assert exact.state == ExecutionStatus.STATE_SUCCEEDED, exact.message
    assert float(exact.message.rsplit(" ", 1)[1]) <= REACHED_TOLERANCE
