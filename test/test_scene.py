"""Obstacles of the scene (model/primitives.py, mesh.py, scene.py) against independent references:
scipy's rotations and minimisers, the winding number, brute force over every obstacle."""

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from ctcr_planner.config import config_dir
from ctcr_planner.model import Robot, Tube, load_robot
from ctcr_planner.model.mesh import TriangleMesh, load_obj
from ctcr_planner.model.primitives import Box, Capsule, Cylinder, Sphere
from ctcr_planner.model.scene import Scene, scene_from_config

RNG = np.random.default_rng(7)
QUATERNION = Rotation.from_euler("xyz", [0.4, -0.7, 1.1]).as_quat()   # (x, y, z, w)
VESSEL = config_dir() / "meshes" / "bent_vessel.obj"


def projected_distance(point, inside_constraints):
    """min |p - x| over the convex set {x : c(x) >= 0 for each c}, by SLSQP (p outside)."""
    constraints = [{"type": "ineq", "fun": c} for c in inside_constraints]
    best = minimize(lambda x: np.sum((x - point) ** 2), np.zeros(3), constraints=constraints,
                    method="SLSQP", options={"ftol": 1e-16, "maxiter": 500})
    return np.sqrt(best.fun)


def local(points, center, quaternion):
    """Points in a body frame by scipy's rotation (independent of rotation_matrix)."""
    return Rotation.from_quat(quaternion).inv().apply(points - center)


def test_box_and_cylinder_distances_match_a_minimiser_outside_and_the_faces_inside():
    center, size = np.array([0.01, -0.02, 0.03]), np.array([0.02, 0.01, 0.04])
    box = Box(center, size, QUATERNION)
    cylinder = Cylinder(center, 0.006, 0.03, QUATERNION)
    points = center + RNG.uniform(-0.04, 0.04, (16, 3))
    for p, d_box, d_cyl in zip(points, box.signed_distance(points), cylinder.signed_distance(points)):
        q = local(p, center, QUATERNION)
        inside_box = [lambda x, i=i, s=s: s / 2 - abs(local(x, center, QUATERNION)[i])
                      for i, s in enumerate(size)]
        expected = (projected_distance(p, inside_box) if np.any(np.abs(q) > size / 2)
                    else -np.min(size / 2 - np.abs(q)))
        assert d_box == pytest.approx(expected, abs=1e-7)
        radial, axial = np.hypot(q[0], q[1]), abs(q[2])
        inside_cylinder = [lambda x: 0.006 ** 2 - np.sum(local(x, center, QUATERNION)[:2] ** 2),
                           lambda x: 0.015 - abs(local(x, center, QUATERNION)[2])]
        expected = (projected_distance(p, inside_cylinder) if radial > 0.006 or axial > 0.015
                    else -min(0.006 - radial, 0.015 - axial))
        assert d_cyl == pytest.approx(expected, abs=1e-7)


def test_sphere_and_capsule_distances_are_the_closed_forms():
    points = RNG.uniform(-0.05, 0.05, (200, 3))
    a, b = np.array([0.0, 0.01, 0.0]), np.array([0.02, 0.01, 0.03])
    t = np.linspace(0, 1, 5001)
    segment = a + t[:, None] * (b - a)
    dense = np.min(np.linalg.norm(points[:, None] - segment[None], axis=2), axis=1)
    np.testing.assert_allclose(Capsule(a, b, 0.004).signed_distance(points), dense - 0.004, atol=4e-6)
    np.testing.assert_allclose(Sphere(a, 0.01).signed_distance(points),
                               np.linalg.norm(points - a, axis=1) - 0.01, atol=1e-15)


def winding_number(points, corners):
    """Generalised winding number (Van Oosterom and Strackee solid angles), 1 inside, 0 outside."""
    a, b, c = (corners[None, :, i] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    det = np.einsum("ptk,ptk->pt", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("ptk,ptk->pt", a, b) * lc
                   + np.einsum("ptk,ptk->pt", a, c) * lb + np.einsum("ptk,ptk->pt", b, c) * la)
    return np.sum(2 * np.arctan2(det, denominator), axis=1) / (4 * np.pi)


@pytest.fixture(scope="module")
def vessel():
    return load_obj(VESSEL, center=(0.01, 0.0, 0.12), orientation=QUATERNION, scale=1e-3)


def triangle_distances(p, corners):
    """Distance of point p to each triangle (T, 3, 3): to its plane where the projection falls
    inside (barycentric), else to the nearest of its three edges (a different algorithm from
    Ericson's regions)."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    height = np.einsum("tk,tk->t", p - a, normal)
    foot = p - height[:, None] * normal
    areas = [np.einsum("tk,tk->t", np.cross(v - foot, w - foot), normal)
             for v, w in ((b, c), (c, a), (a, b))]
    inside = np.all(np.array(areas) >= 0, axis=0)

    def to_segment(u, v):
        t = np.clip(np.einsum("tk,tk->t", p - u, v - u) / np.einsum("tk,tk->t", v - u, v - u), 0, 1)
        return np.linalg.norm(p - (u + t[:, None] * (v - u)), axis=1)

    edges = np.min([to_segment(a, b), to_segment(b, c), to_segment(c, a)], axis=0)
    return np.where(inside, np.abs(height), edges)


def test_the_shipped_vessel_is_a_closed_mesh_and_its_signed_distance_is_exact(vessel):
    assert vessel.closed and len(vessel.triangles) > 500
    corners = vessel.vertices[vessel.triangles]
    world = Rotation.from_quat(QUATERNION).apply(corners.reshape(-1, 3)).reshape(corners.shape)
    world = world + vessel.center
    vertices = world.reshape(-1, 3)
    points = vertices[RNG.integers(0, len(vertices), 400)] + RNG.uniform(-0.004, 0.004, (400, 3))
    inside = winding_number(points, world) > 0.5
    reference = np.array([triangle_distances(p, world).min() for p in points])
    assert 50 < inside.sum() < 350
    np.testing.assert_allclose(vessel.signed_distance(points),
                               np.where(inside, -1.0, 1.0) * reference, atol=1e-12)
    cut = vessel.signed_distance(points, cutoff=0.002)   # exact inside and below the cutoff
    exact = inside | (reference < 0.002)
    np.testing.assert_allclose(cut[exact], vessel.signed_distance(points)[exact], atol=0)
    assert np.all(cut[~exact] >= 0.002)


def test_scene_clearance_equals_brute_force_over_1000_primitives():
    centers = RNG.uniform(-0.2, 0.2, (1000, 3))
    kinds = [Sphere(c, 0.005) if i % 4 == 0 else Capsule(c, c + 0.01, 0.002) if i % 4 == 1
             else Box(c, [0.01, 0.02, 0.005], QUATERNION) if i % 4 == 2
             else Cylinder(c, 0.003, 0.01, QUATERNION) for i, c in enumerate(centers)]
    scene = Scene(kinds)
    points = RNG.uniform(-0.1, 0.1, (500, 3))
    radii = RNG.uniform(0.0005, 0.0011, 500)
    brute = np.array([o.signed_distance(points) - radii for o in kinds])
    found = scene.clearance(points, radii)
    assert found.value == pytest.approx(brute.min(), abs=1e-15)
    assert brute[found.obstacle, found.point] == found.value
    near = set(scene.near(points, 0.01).tolist())
    assert {i for i in range(1000) if brute[i].min() + radii.max() < 0.01} <= near
    assert Scene().clearance(points, radii).value == np.inf


@pytest.mark.parametrize("entry, message", [
    ({"type": "sphere", "center": [0, float("nan"), 0], "radius": 1}, "NaN"),
    ({"type": "sphere", "center": [0, 0, 0], "radius": 0}, "radius"),
    ({"type": "box", "center": [0, 0, 0], "size": [1, 0, 1]}, "size y"),
    ({"type": "box", "center": [0, 0, 0], "size": [1, 1, 1], "orientation": [0, 0, 0, 0]},
     "unit quaternion"),
    ({"type": "cylinder", "center": [0, 0, 0], "radius": 1, "height": -1}, "height"),
    ({"type": "capsule", "start": [0, 0, 0], "end": [0, 0, 1]}, "radius"),
    ({"type": "cone", "center": [0, 0, 0]}, "unknown obstacle type"),
])
def test_invalid_obstacles_are_rejected_with_the_reason(entry, message):
    with pytest.raises(ValueError, match=message):
        scene_from_config([entry])


def test_invalid_meshes_are_rejected_with_the_reason():
    vertices = np.eye(3)
    with pytest.raises(ValueError, match="empty mesh"):
        TriangleMesh(vertices, np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="out of range"):
        TriangleMesh(vertices, [[0, 1, 3]])
    with pytest.raises(ValueError, match="zero area"):
        TriangleMesh(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), [[0, 1, 2]])
    with pytest.raises(ValueError, match="NaN"):
        TriangleMesh(np.array([[0, 0, 0], [1, 0, np.nan], [0, 1, 0.0]]), [[0, 1, 2]])
    assert not TriangleMesh(vertices, [[0, 1, 2]]).closed


def test_scene_config_converts_lengths_and_reads_meshes():
    scene = scene_from_config([{"type": "sphere", "center": [1, 2, 3], "radius": 0.5},
                               {"type": "mesh", "file": "bent_vessel.obj", "scale": 1e-3,
                                "center": [0, 0, 10]}], unit=0.1, base_dir=VESSEL.parent)
    sphere, mesh = scene.obstacles
    np.testing.assert_allclose(sphere.center, [0.1, 0.2, 0.3])
    assert sphere.radius == pytest.approx(0.05)
    np.testing.assert_allclose(mesh.center, [0, 0, 1.0])
    assert mesh.closed


def test_the_surface_radius_is_the_outermost_tube_present():
    robot = load_robot(config_dir() / "robots" / "table1.yaml")
    np.testing.assert_allclose(robot.outer_radii, [0.8e-3, 0.95e-3, 1.1e-3])
    L = [0.04, 0.06, 0.05]            # S_3 = [0, 0.05], S_2 = [0.05, 0.11], S_1 = [0.11, 0.15]
    s = [0.0, 0.03, 0.05, 0.05 + 1e-9, 0.11, 0.12, 0.15]
    np.testing.assert_allclose(robot.surface_radii(s, L),
                               [1.1e-3, 1.1e-3, 1.1e-3, 0.95e-3, 0.95e-3, 0.8e-3, 0.8e-3])
    np.testing.assert_allclose(robot.surface_radii([0.0, 0.01], [0.02, 0.0, 0.0]), [1.1e-3, 0.8e-3])


def test_tube_radii_must_grow_outward():
    tube = Tube(K11=0.01, K33=0.0077, precurvature=(5.0, 0.0, 0.0), max_length=0.3,
                outer_radius=1e-3)
    inner = Tube(K11=0.01, K33=0.0077, precurvature=(5.0, 0.0, 0.0), max_length=0.2,
                 outer_radius=0.5e-3)
    with pytest.raises(ValueError, match="grow outward"):
        Robot((tube, inner))
    with pytest.raises(ValueError, match="outer_radius"):
        Tube(K11=0.01, K33=0.0077, precurvature=(5.0, 0.0, 0.0), max_length=0.3, outer_radius=-1)
    assert Robot((inner, tube)).outer_radii.tolist() == [0.5e-3, 1e-3]
