"""Planning among obstacles (issue 21): the NLP's distance against the exact one, the shipped
sphere example checked independently (a finer forward-kinematics model, closed-form distance),
start in contact, invalid scenes, the check between nodes, collision-free IK terminals first; the
mesh B-spline's accuracy and the vessel example against the exact triangle distance."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from ctcr_planner.model import KinematicsModel
from ctcr_planner.model.primitives import Box, Capsule, Cylinder, Sphere
from ctcr_planner.model.scene import Scene
from ctcr_planner.ocp import PlanStatus, Planner
from ctcr_planner.ocp.avoidance import clear_first
from ctcr_planner.ocp.clearance import (SLOT_SIZE, SMOOTHING, SOFTMIN_TEMPERATURE, mesh_field,
                                        mesh_pose, slot_distance, slot_parameters, softmin)
from ctcr_planner.ocp.collision import backbone_clearance, motion_clearance, surface_points
from ctcr_planner.ocp.examples import find_example, load_example
from ctcr_planner.ocp.ik import IkSolution
from test_reach import fail_free_attempts
from test_scene import triangle_distances

QUATERNION = [0.3, -0.2, 0.5, 0.787401]   # normalised by the primitives
# The tests of one example share its solves (a module fixture): one worker each.
sphere_group = pytest.mark.xdist_group("obstacle_sphere")
vessel_group = pytest.mark.xdist_group("obstacle_vessel")


def test_the_nlp_slot_distance_is_the_exact_distance_from_below():
    p, slot = ca.SX.sym("p", 3), ca.SX.sym("slot", SLOT_SIZE)
    distance = ca.Function("d", [p, slot], [slot_distance(p, slot)])
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.03, 0.03, (400, 3))
    for obstacle in (Sphere([0.001, 0.0, 0.002], 0.01), Capsule([0, 0, -0.01], [0.01, 0.005, 0.01], 0.004),
                     Box([0.0, 0.002, 0.0], [0.02, 0.01, 0.015], QUATERNION),
                     Cylinder([0.0, 0.0, 0.001], 0.008, 0.02, QUATERNION)):
        exact = obstacle.signed_distance(points)
        nlp = np.asarray(distance(points.T, np.repeat(slot_parameters(obstacle)[:, None], 400, 1))).ravel()
        assert np.all(nlp <= exact + 1e-15) and np.all(nlp >= exact - 2 * SMOOTHING), type(obstacle)
    values = ca.SX.sym("v", 3)
    smooth = ca.Function("s", [values], [softmin(values)])
    for v in ([0.01, 0.02, 0.5], [0.003, 0.003, 0.003], [1e3, 0.0, 1e3]):
        assert min(v) - SOFTMIN_TEMPERATURE * np.log(3) <= float(smooth(v)) <= min(v)


def surface_radii(robot, s, L):
    """The outer radius of the outermost tube present at each arclength (tube k up to l_k)."""
    exposed = [sum(L[k:]) for k in range(robot.n_tubes)]
    return np.array([max(t.outer_radius for t, l in zip(robot.tubes, exposed) if si <= l + 1e-12)
                     for si in s])


def independent_clearance(fine, robot, sphere, controls, per_interval=10):
    """Smallest clearance of the interpolated motion to the sphere: a 32-step model's backbone,
    linearly densified to 0.5 mm, the closed-form sphere distance."""
    lowest, X = np.inf, None
    for k in range(len(controls) - 1):
        for j in range(per_interval + 1):
            y = controls[k] + j / per_interval * (controls[k + 1] - controls[k])
            y[:3] = np.maximum(y[:3], 0.0)
            backbone = fine.solve(y, X0=X)
            X = backbone.X
            s = np.append(np.arange(0.0, backbone.s[-1], 5e-4), backbone.s[-1])
            r = np.column_stack([np.interp(s, backbone.s, backbone.r[:, i]) for i in range(3)])
            d = np.linalg.norm(r - sphere.center, axis=1) - sphere.radius
            lowest = min(lowest, float(np.min(d - surface_radii(robot, s, y[:3]))))
    return lowest, backbone.tip_position


def solved_example(name):
    """(example, planner, its plan without the scene, its plan with the scene)."""
    example = load_example(find_example(name))
    planner = Planner(example.robot, intervals=example.intervals)
    free = planner.solve(dataclasses.replace(example.problem, obstacles=Scene()))
    planned = planner.solve(example.problem, time_limit=60)
    return example, planner, free, planned


@pytest.fixture(scope="module")
def sphere_example():
    return solved_example("obstacle_sphere")


@sphere_group
def test_the_sphere_example_goes_around_the_sphere_the_free_plan_passes_through(sphere_example):
    example, planner, free, planned = sphere_example
    fine = KinematicsModel(example.robot, substeps=32)
    (sphere,) = example.problem.obstacles.obstacles
    assert free.status == PlanStatus.SUCCEEDED
    assert independent_clearance(fine, example.robot, sphere, free.controls)[0] < -sphere.radius / 2
    assert planned.status == PlanStatus.SUCCEEDED, planned.message
    lowest, tip = independent_clearance(fine, example.robot, sphere, planned.controls)
    assert lowest >= example.problem.clearance / 2
    assert lowest == pytest.approx(planned.min_clearance, abs=2e-5)
    assert np.linalg.norm(tip - example.problem.target_position) <= 1e-3


@sphere_group
def test_the_check_sees_a_collision_between_the_nodes(sphere_example):
    example, planner, free, _ = sphere_example
    between = planner.model.solve((free.controls[5] + free.controls[6]) / 2)   # t = 0.55
    tip = between.tip_position
    nodes = np.vstack([b.r for b in free.backbones])
    radius = 0.9 * (np.min(np.linalg.norm(nodes - tip, axis=1)) - 2e-3)   # clear of every node
    problem = dataclasses.replace(example.problem, obstacles=Scene([Sphere(tip, radius)]))
    result = dataclasses.replace(free, collisions=[])
    status, message = planner.verifier.clearance_check(result, problem)
    assert status == PlanStatus.COLLISION and result.min_clearance < 0
    assert all(0.5 < v.t < 0.6 for v in result.collisions), message


@sphere_group
def test_a_start_in_contact_is_reported_not_planned_from(sphere_example):
    example, planner, _, _ = sphere_example
    start = planner.model.solve(example.problem.initial_controls)
    inside = Sphere(start.r[len(start.s) // 2] + [0.0015, 0.0, 0.0], 0.001)   # 0.5 mm overlap
    result = planner.solve(dataclasses.replace(example.problem, obstacles=Scene([inside])))
    assert result.status == PlanStatus.COLLISION and result.iterations == 0
    assert -1.1e-3 < result.min_clearance < -0.3e-3   # 0.5 mm from the centreline, radius 0.8-1.1
    assert "start configuration is in collision" in result.message


@pytest.mark.parametrize("obstacles, reason", [
    ([{"type": "sphere"}], "unknown obstacle type"),
    ("spheres", "unknown obstacle type"),
])
@sphere_group
def test_a_bad_scene_is_an_invalid_request(sphere_example, obstacles, reason):
    example, planner, _, _ = sphere_example
    result = planner.solve(dataclasses.replace(example.problem, obstacles=obstacles))
    assert result.status == PlanStatus.INVALID_REQUEST and reason in result.message


@sphere_group
def test_the_fixed_terminal_attempt_goes_around_the_sphere(sphere_example, monkeypatch):
    """Every free-terminal attempt made to fail: the attempt with y(t_m) fixed to the first
    (collision-free) IK solution runs through the clearance rows and their refinement too, and
    its plan keeps the clearance by the independent check."""
    example, planner, _, _ = sphere_example
    fixed = fail_free_attempts(planner, monkeypatch)
    result = planner.solve(example.problem, time_limit=60)
    assert result.status == PlanStatus.SUCCEEDED, result.message
    assert "fixed to the first IK solution" in result.message and len(fixed) == 1
    np.testing.assert_allclose(result.controls[-1], fixed[0], rtol=0, atol=1e-9)
    (sphere,) = example.problem.obstacles.obstacles
    fine = KinematicsModel(example.robot, substeps=32)
    lowest, tip = independent_clearance(fine, example.robot, sphere, result.controls)
    assert lowest >= example.problem.clearance / 2
    assert np.linalg.norm(tip - example.problem.target_position) <= 1e-3


@sphere_group
def test_collision_free_ik_terminals_come_first(sphere_example):
    example, planner, free, _ = sphere_example
    problem = example.problem
    y_clear, y_hit = free.controls[-1], free.controls[5]
    hit = planner.model.solve(y_hit)
    problem = dataclasses.replace(problem, obstacles=Scene([Sphere(hit.tip_position, 0.002)]))

    def solution(y):
        backbone = planner.model.solve(y)
        return IkSolution(y, planner.model.beta0(backbone), backbone.tip_position,
                          backbone.tip_tangent, backbone.tip_quaternion, 0.0, 0.0, 0.0)

    ordered = list(clear_first(planner, problem, [solution(y_hit), solution(y_clear)]))
    np.testing.assert_array_equal(ordered[0].controls, y_clear)
    np.testing.assert_array_equal(ordered[1].controls, y_hit)


@pytest.fixture(scope="module")
def vessel_example():
    return solved_example("obstacle_vessel")


@vessel_group
def test_the_mesh_b_spline_is_within_a_tenth_of_a_millimetre_near_the_vessel(vessel_example):
    example = vessel_example[0]
    (mesh,) = example.problem.obstacles.obstacles
    field = mesh_field(mesh)
    p, pose = ca.SX.sym("p", 3), ca.SX.sym("pose", 12)
    distance = ca.Function("d", [p, pose], [field.distance(p, pose)])
    rng = np.random.default_rng(5)
    vertices = mesh.vertices @ mesh.rotation.T + mesh.center
    points = vertices[rng.integers(0, len(vertices), 2000)] + rng.uniform(-0.006, 0.006, (2000, 3))
    exact = mesh.signed_distance(points)
    spline = np.asarray(distance(points.T, np.repeat(mesh_pose(mesh)[:, None], 2000, 1))).ravel()
    band = (exact > 0.5e-3) & (exact < 6e-3)   # where the clearance rows act
    assert band.sum() > 500
    assert np.abs(spline - exact)[band].max() < 1e-4


@vessel_group
def test_the_vessel_example_keeps_clear_of_the_mesh_by_the_exact_triangle_distance(vessel_example):
    example, planner, free, planned = vessel_example
    (mesh,) = example.problem.obstacles.obstacles
    assert free.status == PlanStatus.SUCCEEDED and free.backbones is not None
    lowest, _ = motion_clearance(planner.model, example.problem.obstacles, free.times, free.controls,
                                 free.backbones)
    assert lowest.value < -2e-3   # the obstacle-free plan passes through the vessel
    assert planned.status == PlanStatus.SUCCEEDED, planned.message
    assert planned.min_clearance >= example.problem.clearance / 2
    assert planned.tip_position_error <= 1e-3
    # the closest configuration, against every triangle by the test's own point-triangle distance
    k = int(np.argmin([backbone_clearance(example.robot, example.problem.obstacles, b).value
                       for b in planned.backbones]))
    points, arclengths, radii = surface_points(example.robot, planned.backbones[k])
    corners = mesh.vertices[mesh.triangles] @ mesh.rotation.T + mesh.center
    distances = np.array([triangle_distances(point, corners).min() for point in points])
    assert np.min(distances - radii) >= example.problem.clearance / 2
    assert np.min(distances - radii) >= planned.min_clearance - 1e-12
