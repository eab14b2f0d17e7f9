"""Streaming replanning (issue 17): planner_node with ``streaming`` and sim_node, in-process.

A target moves along a circle at 10 Hz for 2 s, then a burst of targets comes faster than the
planner solves (a teleoperation device that sends faster). The checks read the trajectories with
the test's own zero-order hold (not the nodes' code): each trajectory commands its point's
velocity from its stamp + time_from_start until the next point, the newest started trajectory
wins. The lookahead (2 s) is longer than any solve under load, so every trajectory reaches the sim
before its start; the time limit is one no load reaches. Run once per module (xdist group).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import make_harness
from rclpy.parameter import Parameter
from trajectory_msgs.msg import JointTrajectory
from test_nodes import SOLVE_TIMEOUT, Graph, pose
from test_sim_faults import NAMES, START, Sim, trajectory

from ctcr_planner.model import load_robot, shared_model
from ctcr_planner.msg import ExecutionStatus, PlanResult
from ctcr_planner.nodes.common import resolve_robot_file
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS
from ctcr_planner.nodes.topics import EXECUTED_TRAJECTORY_QOS
from ctcr_planner.ocp import Planner, PlanProblem, PlanStatus, TerminalMode, Weights
from ctcr_planner.ocp.problem import NAVIGATION_DISTANCE_SMOOTHING, validate_problem
from ctcr_planner.ocp.warm import moved_warm_start

pytestmark = pytest.mark.xdist_group("streaming")

LOOKAHEAD = 2.0          # s, streaming_lookahead
RATE, SECONDS = 10.0, 2.0
BURST = 4                # targets sent back to back after the circle
RADIUS = 0.005           # m
NS = 1e9
TOLERANCE = 1e-9         # joint units (m, rad)
MAX_STATE_GAP = 0.5      # s: the longest silence of the sim's joint_states (published at 100 Hz)


def seconds(duration) -> float:
    return duration.sec + 1e-9 * duration.nanosec


def stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Commanded:
    """What the received trajectories command (the test's own reading, module docstring)."""

    def __init__(self, trajectories):
        self.items = sorted(
            ((stamp(t), np.array([seconds(p.time_from_start) for p in t.points]),
              np.array([p.positions for p in t.points]), np.array([p.velocities for p in t.points]))
             for t in trajectories), key=lambda item: item[0])

    def velocity(self, s: float) -> np.ndarray:
        started = [item for item in self.items if item[0] <= s]
        if not started:
            return np.zeros(len(NAMES))
        start, times, _, velocities = started[-1]
        tau = (s - start) / NS
        if tau >= times[-1]:
            return np.zeros(len(NAMES))
        return velocities[np.searchsorted(times, tau, side="right") - 1]

    def displacement(self, a: int, b: int) -> np.ndarray:
        """int_a^b of the commanded velocity [ns], piece by piece between its breakpoints."""
        breaks = {a, b}
        for start, times, _, _ in self.items:
            breaks.update(t for t in (start + int(round(tk * NS)) for tk in times) if a < t < b)
        points = sorted(breaks)
        return sum((self.velocity(t0) * (t1 - t0) / NS for t0, t1 in zip(points, points[1:])),
                   np.zeros(len(NAMES)))


def circle_targets():
    robot = load_robot(resolve_robot_file("robots/table1.yaml"))
    tip = shared_model(robot).solve(np.array(PAPER_INITIAL_CONTROLS)).tip_position
    angles = 2 * np.pi * np.arange(int(RATE * SECONDS) + BURST) / (RATE * SECONDS)
    return tip + RADIUS * np.stack([np.cos(angles) - 1, np.sin(angles), 0 * angles], axis=1)


@pytest.fixture(scope="module")
def streamed():
    """The run: (graph, targets); the graph's received messages are the evidence."""
    ros = make_harness("single")
    try:
        graph = Graph(ros, planner=[Parameter("streaming", value=True),
                                    Parameter("streaming_lookahead", value=LOOKAHEAD),
                                    Parameter("streaming_time_limit", value=SOLVE_TIMEOUT)])
        graph.wait_for_joint_state()
        # every trajectory (the Graph's latched depth-1 subscription may keep only the newest)
        graph.trajectories = []
        graph.user.create_subscription(JointTrajectory, "planned_trajectory",
                                       graph.trajectories.append, EXECUTED_TRAJECTORY_QOS)
        targets = circle_targets()
        circle = int(RATE * SECONDS)
        for target in targets[:circle]:
            graph.publish("target_pose", pose(target))
            ros.spin_for(1 / RATE)
        for target in targets[circle:]:
            graph.publish("target_pose", pose(target))
        results, statuses = graph.received["plan_result"], graph.received["execution_status"]
        assert ros.spin_until(lambda: len(results) >= len(targets), SOLVE_TIMEOUT)
        planned = sum(r.status == PlanResult.STATUS_SUCCEEDED for r in results)
        assert ros.spin_until(lambda: len(graph.trajectories) >= planned)
        last = graph.trajectories[-1]
        final = (ExecutionStatus.STATE_SUCCEEDED, ExecutionStatus.STATE_ABORTED)
        assert ros.spin_until(lambda: any(
            s.state in final and s.trajectory_stamp == last.header.stamp for s in statuses),
            LOOKAHEAD + 30), [(s.state, s.message) for s in statuses[-3:]]
        ros.spin_for(0.1)
        yield graph, targets
    finally:
        ros.close()


def test_each_target_gets_one_result_and_the_latest_wins(streamed):
    graph, targets = streamed
    results = graph.received["plan_result"]
    assert len(results) == len(targets) and len({r.request_id for r in results}) == len(targets)
    preempted = [r for r in results if r.status == PlanResult.STATUS_PREEMPTED]
    assert all(r.status in (PlanResult.STATUS_SUCCEEDED, PlanResult.STATUS_PREEMPTED)
               for r in results), [(r.status, r.message) for r in results]
    # a queued target is dropped for a newer one; a running streamed solve is never preempted
    assert preempted and all("before its solve started" in r.message for r in preempted), \
        [r.message for r in preempted]
    last = max(results, key=lambda r: int(r.request_id.split("-")[1]))
    assert last.status == PlanResult.STATUS_SUCCEEDED, last.message
    tip = last.final_tip_position
    assert np.linalg.norm(np.array([tip.x, tip.y, tip.z]) - targets[-1]) <= 1e-3
    planned = [r for r in results if r.status == PlanResult.STATUS_SUCCEEDED]
    assert len(graph.trajectories) == len(planned)   # each plan is published
    assert all(len(r.points) == 3 for r in planned)                     # streaming_intervals


def test_every_trajectory_starts_at_the_sims_state_when_it_takes_over(streamed):
    graph, _ = streamed
    trajectories = graph.trajectories
    commanded = Commanded(trajectories)
    states = [(stamp(s), np.array(s.position)) for s in graph.received["joint_states"]]
    starts = [item[0] for item in commanded.items] + [np.inf]
    checked = 0
    for (start, times, positions, velocities), end in zip(commanded.items, starts[1:]):
        window = min(end, start + times[1] * NS)
        during = [(s, p) for s, p in states if start <= s < window]
        if not during:   # replaced within one gap of the sim's joint states (a burst of fast
            # plans, the sim's timer late under a loaded suite): that gap must still be short
            before = max((s for s, _ in states if s < start), default=-np.inf)
            after = min((s for s, _ in states if s >= window), default=np.inf)
            assert after - before <= MAX_STATE_GAP * NS, \
                f"no joint state for {(after - before) / NS:.3f} s around a trajectory's start"
        checked += bool(during)
        for s, position in during:
            np.testing.assert_allclose(position, positions[0] + velocities[0] * (s - start) / NS,
                                       atol=TOLERANCE, rtol=0)
    assert checked >= len(commanded.items) // 2, (checked, len(commanded.items))
    result_stamps = sorted(stamp(r) for r in graph.received["plan_result"])
    assert min(starts[:-1]) > result_stamps[0]   # stamped ahead: the lookahead
    last = graph.trajectories[-1]   # started where the sim was, so it ends on its last point
    end = [s for s in graph.received["execution_status"] if s.trajectory_stamp == last.header.stamp
           and s.state != ExecutionStatus.STATE_EXECUTING]
    assert end[-1].state == ExecutionStatus.STATE_SUCCEEDED, end[-1].message


def test_the_sims_velocity_is_the_executing_trajectorys_across_replacements(streamed):
    """At every joint state the velocity is the one the trajectory executing then commands, and
    the state moves by the commanded velocity's integral: continuous in position, and a
    replacement changes the velocity only by what the two plans command."""
    graph, _ = streamed
    commanded = Commanded(graph.trajectories)
    first = commanded.items[0][0]
    states = [s for s in graph.received["joint_states"] if stamp(s) >= first]
    for before, after in zip(states, states[1:]):
        np.testing.assert_allclose(after.velocity, commanded.velocity(stamp(after)), atol=1e-12,
                                   rtol=0, err_msg=f"velocity at {stamp(after)}")
        np.testing.assert_allclose(np.subtract(after.position, before.position),
                                   commanded.displacement(stamp(before), stamp(after)),
                                   atol=TOLERANCE, rtol=0, err_msg=f"state at {stamp(after)}")
    moving = [start for start, *_ in commanded.items[1:]
              if np.abs(commanded.velocity(start - 1)).max() > 1e-3]
    assert len(moving) >= len(commanded.items) // 2, "replacements of a moving robot expected"


def test_the_sim_takes_a_trajectory_over_at_its_stamp_from_the_state_it_holds(ros):
    """sim_node alone: A starts in 0.3 s; B, stamped 0.15 s into A with its first point 1 mm off,
    replaces A there and is integrated from the state held (the state stays continuous; B then
    ends ABORTED, it did not start there); C, stamped after D but sent first, is dropped by D."""
    sim = Sim(ros)
    now = sim.node.get_clock().now().nanoseconds
    rate = np.zeros(len(NAMES))
    rate[NAMES.index("tube1_extension")] = 0.02
    times = np.array([0.0, 0.3])
    a = trajectory(times, START + times[:, None] * rate, [rate, 0 * rate])
    a.header.stamp.sec, a.header.stamp.nanosec = divmod(now + 300_000_000, 1_000_000_000)
    offset, back = START + 0.15 * rate + 1e-3, times / 2
    b = trajectory(back, offset + back[:, None] * -rate, [-rate, 0 * rate])
    b.header.stamp.sec, b.header.stamp.nanosec = divmod(now + 450_000_000, 1_000_000_000)
    sim.publisher.publish(a)   # depth 1: B only once A is there
    assert ros.spin_until(lambda: sim.node._queued)
    sim.publisher.publish(b)
    assert ros.spin_until(lambda: sum(s.state in (ExecutionStatus.STATE_SUCCEEDED,
                                                  ExecutionStatus.STATE_ABORTED)
                                      for s in sim.statuses) >= 2)
    ended = [s for s in sim.statuses if s.state == ExecutionStatus.STATE_ABORTED]
    assert "replaced" in ended[0].message and ended[0].trajectory_stamp == a.header.stamp
    assert "did not start at the current state" in ended[1].message, ended[1].message
    executing = [s for s in sim.statuses if s.state == ExecutionStatus.STATE_EXECUTING
                 and s.trajectory_stamp == b.header.stamp]
    assert "velocity jump 0.04 (tube1_extension" in executing[0].message, executing[0].message
    commanded = Commanded([a, b])
    states = [s for s in sim.joint_states if stamp(s) >= stamp(a)]
    for before, after in zip(states, states[1:]):
        np.testing.assert_allclose(np.subtract(after.position, before.position),
                                   commanded.displacement(stamp(before), stamp(after)),
                                   atol=TOLERANCE, rtol=0)
    np.testing.assert_allclose(sim.joint_states[-1].position, START, atol=TOLERANCE)   # back

    count = len(sim.statuses)
    now = sim.node.get_clock().now().nanoseconds
    c, d = (trajectory(times, np.tile(sim.joint_states[-1].position, (2, 1)), [0 * rate] * 2)
            for _ in range(2))
    c.header.stamp.sec, c.header.stamp.nanosec = divmod(now + 400_000_000, 1_000_000_000)
    d.header.stamp.sec, d.header.stamp.nanosec = divmod(now + 200_000_000, 1_000_000_000)
    sim.publisher.publish(c)
    assert ros.spin_until(lambda: sim.node._queued)
    sim.publisher.publish(d)
    assert ros.spin_until(lambda: any(s.state == ExecutionStatus.STATE_SUCCEEDED
                                      for s in sim.statuses[count:]))
    later = sim.statuses[count:]
    assert [s.trajectory_stamp for s in later if s.state == ExecutionStatus.STATE_ABORTED] == \
        [c.header.stamp] and "before its start" in later[0].message
    assert {s.trajectory_stamp.nanosec for s in later
            if s.state == ExecutionStatus.STATE_EXECUTING} == {d.header.stamp.nanosec}


def test_a_warm_start_from_another_start_is_moved_to_it():
    """ocp.warm: the earlier plan's point moved to the new y(0): the straight motion from y(0) to
    the earlier end at the time nodes (written out here), the earlier multipliers kept; from the
    same y(0) the earlier state itself."""
    robot = load_robot(resolve_robot_file("robots/table1.yaml"))
    planner = Planner(robot, intervals=2, share_builds=True)
    reach = dict(length_unit=0.1, terminal_mode=TerminalMode.CONSTRAINT,
                 distance_smoothing=NAVIGATION_DISTANCE_SMOOTHING)   # as planner_node
    first = planner.solve(PlanProblem(np.array(PAPER_INITIAL_CONTROLS), circle_targets()[1],
                                      Weights(400, 0, 50, 5), **reach))
    assert first.status == PlanStatus.SUCCEEDED, first.message
    moved_start = first.controls[1]
    problem = validate_problem(PlanProblem(moved_start, circle_targets()[2], Weights(400, 0, 50, 5),
                                           **reach), robot, 2)
    built = planner.built_nlp(problem)
    state = moved_warm_start(planner, built, problem, planner.model.solve(moved_start), first)
    Y = built.ocp.variables.unpack(state.w)[0]
    expected = moved_start[:, None] + np.array([0.0, 0.5, 1.0]) * (first.controls[-1] - moved_start)[:, None]
    np.testing.assert_allclose(Y, expected, atol=1e-12)
    assert state.lam_g is first.solver_state.lam_g and state.key == first.solver_state.key
    same = validate_problem(dataclasses.replace(problem, initial_controls=first.controls[0]), robot, 2)
    assert moved_warm_start(planner, built, same, None, first) is first.solver_state
