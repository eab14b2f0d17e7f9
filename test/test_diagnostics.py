"""/diagnostics of planner_node, sim_node and recorder_node (diagnostic_msgs/DiagnosticArray, 1 Hz):
levels by the diagnostics conventions, and the values each node reports.

A node's status is computed when it publishes, so the first array whose counts include an event
shows that event's level (no wait for a given time)."""

from __future__ import annotations

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from std_msgs.msg import String
from test_nodes import INTERVALS, SIM_RATE, SOLVE_TIMEOUT, Graph, plan_request_6_1
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ctcr_planner.model.joints import joint_names
from ctcr_planner.msg import PlanResult
from ctcr_planner.nodes.sim_node import SimNode
from ctcr_planner.nodes.topics import EXECUTED_TRAJECTORY_QOS, QOS

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class Monitor:
    """Every DiagnosticStatus on /diagnostics, by name."""

    def __init__(self, ros, node):
        self.ros = ros
        self.statuses: dict[str, list[DiagnosticStatus]] = {}
        node.create_subscription(DiagnosticArray, "/diagnostics", self._take, QOS["diagnostics"])

    def _take(self, array: DiagnosticArray) -> None:
        for status in array.status:
            self.statuses.setdefault(status.name, []).append(status)

    def first(self, name: str, condition) -> tuple[DiagnosticStatus, dict[str, str]]:
        """The first status of ``name`` (with its values as a dict) for which ``condition(values)``
        holds."""
        def found():
            return next(((s, v) for s in self.statuses.get(name, [])
                         if condition(v := {kv.key: kv.value for kv in s.values})), None)
        assert self.ros.spin_until(lambda: found() is not None, SOLVE_TIMEOUT), \
            (name, [(s.level, s.message) for s in self.statuses.get(name, [])])
        return found()


class FailingPlanner:
    def solve(self, problem, callback, time_limit):
        raise RuntimeError("planted solver fault")


def test_a_solver_error_is_error_and_a_good_plan_makes_it_ok_again(ros):
    graph = Graph(ros, sim=False)
    monitor = Monitor(ros, graph.user)
    node = graph.planner
    assert ros.spin_until(node.solver_ready.is_set, SOLVE_TIMEOUT)
    status, values = monitor.first("planner_node: planner", lambda v: v["solver ready"] == "true")
    assert status.level == OK and values["requests"] == "0" and status.hardware_id == "table1"

    node._planner = lambda intervals: FailingPlanner()
    graph.publish("plan_request", plan_request_6_1("broken"))
    assert graph.next_result().status == PlanResult.STATUS_SOLVER_ERROR
    status, values = monitor.first("planner_node: planner", lambda v: v["requests"] == "1")
    assert status.level == ERROR and "broken" in status.message, status.message
    assert values["solver errors"] == "1" and values["last status"] == "SOLVER_ERROR"

    graph.publish("plan_request", plan_request_6_1("bad", intervals=500))   # the client's fault
    assert graph.next_result().status == PlanResult.STATUS_INVALID_REQUEST
    status, values = monitor.first("planner_node: planner", lambda v: v["requests"] == "2")
    assert status.level == ERROR and values["rejected"] == "1"

    del node._planner   # the real planners again
    graph.publish("plan_request", plan_request_6_1("good", intervals=INTERVALS))
    result = graph.next_result()
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    status, values = monitor.first("planner_node: planner", lambda v: v["requests"] == "3")
    assert status.level == OK, status.message
    assert values["last status"] == "SUCCEEDED" and values["solves"] == "1"
    assert float(values["solve time max [s]"]) == float(values["solve time last [s]"]) > 0


def trajectory(start, velocities, duration_ns: int = 200_000_000, names=None) -> JointTrajectory:
    names = names or joint_names(3)
    return JointTrajectory(joint_names=names, points=[
        JointTrajectoryPoint(positions=list(start), velocities=list(velocities),
                             time_from_start=time_from_start)
        for time_from_start in (Duration(), Duration(nanosec=duration_ns))])


def test_the_sim_warns_of_rejected_and_clamped_trajectories(ros):
    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[
        Parameter("rate_hz", value=SIM_RATE)]))
    user = ros.node("user")
    monitor = Monitor(ros, user)
    publisher = user.create_publisher(JointTrajectory, "planned_trajectory",
                                      EXECUTED_TRAJECTORY_QOS)
    assert ros.wait_for_subscribers(publisher)
    name = "sim_node: driver"
    status, values = monitor.first(name, lambda v: True)
    assert status.level == OK and values["trajectories"] == "0"

    start = sim.joints.tolist()
    publisher.publish(trajectory(start, [0.0] * 6, names=["a"] * 6))
    status, values = monitor.first(name, lambda v: v["rejected"] == "1")
    assert status.level == WARN and "rejected" in status.message

    velocities = [0.0] * 6
    velocities[2] = 0.5   # tube3_extension 0.05 m -> past its 0.11 m limit in 0.2 s: clamped
    publisher.publish(trajectory(start, velocities))
    status, values = monitor.first(name, lambda v: v["aborted"] == "1")
    assert status.level == WARN and values["clamped"] == "1"
    assert values["clamped joints"] == "tube3_extension"

    publisher.publish(trajectory(sim.joints.tolist(), [0.0] * 6))
    status, values = monitor.first(name, lambda v: v["succeeded"] == "1")
    assert status.level == OK and values["trajectories"] == "2", (status.message, values)


def test_the_recorder_reports_written_messages_and_warns_of_skipped_topics(ros, tmp_path):
    from bag_traffic import EXCLUDE

    from ctcr_planner.nodes.recorder_node import RecorderNode

    recorder = ros.add(RecorderNode(context=ros.context, parameter_overrides=[
        Parameter("bag", value=str(tmp_path / "bag")), Parameter("discovery_period", value=0.05),
        Parameter("exclude", value=EXCLUDE)]))
    user = ros.node("user")
    monitor = Monitor(ros, user)
    chatter = user.create_publisher(String, "chatter", 10)
    assert ros.spin_until(lambda: "/chatter" in recorder.recorder.counts())
    for k in range(3):
        chatter.publish(String(data=f"m{k}"))
    status, values = monitor.first("recorder: recorder", lambda v: v["messages written"] == "3")
    assert status.level == OK and values["messages dropped"] == "0"
    assert values["topics recorded"] == "1" and status.hardware_id == str(tmp_path / "bag")

    # A topic with two types (one DDS participant cannot publish both): skipped as discover() does
    recorder.recorder._skip("/mixed", ("std_msgs/msg/String", "std_msgs/msg/Int32"), "several types")
    status, values = monitor.first("recorder: recorder", lambda v: "/mixed" in v["topics skipped"])
    assert status.level == WARN and "/mixed" in status.message

