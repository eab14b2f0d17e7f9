"""The obstacles topic (issue 21) through planner_node and sim_node in one in-process executor:
the sphere example from `obstacles` to `planned_trajectory` and its execution with the clearance
reported, bad obstacle sets answered INVALID_REQUEST with the reason, ObstacleSet round trips."""

import numpy as np
import pytest
from geometry_msgs.msg import Point
from rclpy.parameter import Parameter
from shape_msgs.msg import Mesh, SolidPrimitive
from std_msgs.msg import Header
from test_nodes import FRAME, Graph
from visualization_msgs.msg import Marker, MarkerArray

from ctcr_planner.model import shared_model
from ctcr_planner.model.mesh import load_obj
from ctcr_planner.model.primitives import Box, Capsule, Cylinder, Sphere
from ctcr_planner.model.scene import Scene
from ctcr_planner.msg import ExecutionStatus, ObstacleSet, PlanResult
from ctcr_planner.nodes.obstacles import obstacle_message, scene_from_message
from ctcr_planner.nodes.plan_messages import request_from_problem
from ctcr_planner.nodes.sim_node import PAPER_INITIAL_CONTROLS
from ctcr_planner.nodes.topics import QOS
from ctcr_planner.ocp import InvalidProblem, PlanStatus
from ctcr_planner.ocp.examples import find_example, load_example

SOLVE_TIMEOUT = 120.0   # s: the clearance NLP's build and a few solves on a loaded machine


def obstacle_graph(ros, scene=None, **planner):
    """The test graph with an obstacles publisher; ``scene`` is published before the planner and
    the sim exist (latched: they must still get it)."""
    publisher = ros.node("scene").create_publisher(ObstacleSet, "obstacles", QOS["obstacles"])
    if scene is not None:
        publisher.publish(obstacle_message(scene, Header(frame_id=FRAME)))
    graph = Graph(ros, planner=[Parameter(k, value=v) for k, v in planner.items()])
    graph.obstacles = publisher
    graph.user.create_subscription(MarkerArray, "obstacle_markers",
                                   graph.received["obstacle_markers"].append, QOS["obstacle_markers"])
    return graph


def test_the_sphere_example_through_ros_goes_around_and_the_sim_reports_its_clearance(ros):
    example = load_example(find_example("obstacle_sphere"))
    graph = obstacle_graph(ros, example.problem.obstacles, intervals=example.intervals)
    markers = graph.latest("obstacle_markers").markers
    assert [m.type for m in markers[1:]] == [Marker.SPHERE]
    assert markers[1].scale.x == pytest.approx(2 * example.problem.obstacles.obstacles[0].radius)
    graph.wait_for_joint_state()
    request = request_from_problem(example.problem, example.intervals, FRAME)
    request.request_id, request.time_limit = "sphere", 60.0   # a loaded machine: not 3 s
    graph.publish("plan_request", request)
    result = graph.next_result(SOLVE_TIMEOUT)
    assert result.status == PlanResult.STATUS_SUCCEEDED, result.message
    assert result.min_clearance >= example.problem.clearance / 2
    assert graph.latest("planned_trajectory").points   # published before its result
    assert graph.ros.spin_until(lambda: any(s.state == ExecutionStatus.STATE_SUCCEEDED
                                            for s in graph.received["execution_status"]),
                                SOLVE_TIMEOUT)
    done = next(s for s in graph.received["execution_status"]
                if s.state == ExecutionStatus.STATE_SUCCEEDED)
    assert 0 < done.min_clearance < np.inf
    assert done.min_clearance >= result.min_clearance - 1e-4   # sampled more coarsely


def _sphere(radius):
    return SolidPrimitive(type=SolidPrimitive.SPHERE, dimensions=[radius])


def _set(primitives=(), poses=None, meshes=(), mesh_poses=None):
    from geometry_msgs.msg import Pose
    msg = ObstacleSet(header=Header(frame_id=FRAME), primitives=list(primitives),
                      meshes=list(meshes))
    msg.primitive_poses = poses if poses is not None else [Pose() for _ in primitives]
    msg.mesh_poses = mesh_poses if mesh_poses is not None else [Pose() for _ in meshes]
    return msg


def _nan_pose():
    from geometry_msgs.msg import Pose
    pose = Pose()
    pose.position.x = float("nan")
    return pose


BAD_SETS = [
    (_set([_sphere(0.01)], [_nan_pose()]), "NaN"),
    (_set([_sphere(0.0)]), "radius"),
    (_set([SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.01, 0.0, 0.01])]), "size y"),
    (_set(meshes=[Mesh(vertices=[Point(), Point(x=1.0), Point(y=1.0)])]), "empty mesh"),
    (_set([SolidPrimitive(type=SolidPrimitive.CONE, dimensions=[0.01, 0.01])]), "unknown shape type"),
    (_set([_sphere(0.01)], []), "primitive_poses"),
]


def test_bad_obstacle_sets_make_requests_invalid_with_the_reason_until_a_good_one(ros):
    from test_nodes import plan_request_6_1
    graph = obstacle_graph(ros)
    for number, (bad, reason) in enumerate(BAD_SETS):
        graph.obstacles.publish(bad)
        assert ros.spin_until(lambda: _rejects(graph.planner, reason)), reason
        graph.publish("plan_request", plan_request_6_1(f"bad{number}"))
        result = graph.next_result()
        assert result.status == PlanResult.STATUS_INVALID_REQUEST and reason in result.message
    graph.obstacles.publish(_set())   # an empty set: no obstacles
    assert ros.spin_until(lambda: not _rejects(graph.planner, ""))
    graph.publish("plan_request", plan_request_6_1("good", time_limit=60.0))
    assert graph.next_result().status == PlanResult.STATUS_SUCCEEDED
    _request_scenes_are_planned_around_and_validated(graph, plan_request_6_1)


def _request_scenes_are_planned_around_and_validated(graph, plan_request_6_1):
    """A request's own obstacles (use_request_obstacles) replace the topic's set for that request
    only: a sphere on the start's backbone makes it COLLISION (start in contact, no solve), a bad
    set INVALID_REQUEST; the topic's set (empty) still holds for the next request."""
    start = shared_model(graph.planner.robot).solve(PAPER_INITIAL_CONTROLS)
    middle = start.r[len(start.s) // 2]
    touching = _set([_sphere(0.002)], [_pose_at(middle)])
    for request_id, scene, status, reason in (
            ("contact", touching, PlanResult.STATUS_COLLISION, "start configuration is in collision"),
            ("bad", BAD_SETS[0][0], PlanResult.STATUS_INVALID_REQUEST, BAD_SETS[0][1])):
        graph.publish("plan_request", plan_request_6_1(request_id, use_request_obstacles=True,
                                                       obstacles=scene))
        result = graph.next_result()
        assert (result.request_id, result.status) == (request_id, status), result.message
        assert reason in result.message
    assert len(graph.planner.obstacles.current()) == 0   # the topic's set is unchanged
    graph.publish("plan_request", plan_request_6_1("topic", obstacles=touching, time_limit=60.0))
    assert graph.next_result().status == PlanResult.STATUS_SUCCEEDED   # the flag is off


def _pose_at(point):
    from geometry_msgs.msg import Pose
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(c) for c in point)
    return pose


def _rejects(planner, reason) -> bool:
    try:
        planner.obstacles.current()
    except InvalidProblem as exc:
        return reason in str(exc)
    return False


def test_obstacle_sets_round_trip_every_kind():
    quaternion = [0.1, -0.3, 0.2, 0.927]
    vessel = load_obj(find_example("obstacle_vessel").parent / "../meshes/bent_vessel.obj",
                      center=[0.01, 0, 0.1], orientation=quaternion, scale=1e-3)
    scene = Scene([Sphere([0, 0, 0.1], 0.004), Capsule([0.01, 0, 0.1], [0.02, 0.01, 0.12], 0.002),
                   Capsule([0.01, 0, 0.1], [0.01, 0, 0.1], 0.002),
                   Box([0, 0.02, 0.1], [0.01, 0.02, 0.03], quaternion),
                   Cylinder([0, -0.02, 0.1], 0.003, 0.02, quaternion), vessel])
    back = scene_from_message(obstacle_message(scene, Header(frame_id=FRAME)), FRAME)
    points = np.random.default_rng(0).uniform(-0.03, 0.03, (200, 3)) + [0, 0, 0.1]
    for a, b in zip(scene.obstacles, back.obstacles, strict=True):
        assert type(a) is type(b)
        np.testing.assert_allclose(a.signed_distance(points), b.signed_distance(points), atol=1e-12)
    with pytest.raises(InvalidProblem, match="frame"):
        scene_from_message(obstacle_message(scene, Header(frame_id="world")), FRAME)
    assert int(PlanStatus.COLLISION) == PlanResult.STATUS_COLLISION
