"""Obstacle clearance rows of the NLP (issue 21): distance(r(s_j)(t_k)) >= surface radius(s_j) +
clearance at every time node t_1..t_m and every point s_j of the backbone, exact derivatives. No ROS.

Points: the backbone samples of the model (node 0 and every RK4 sub-step) and SUBPOINTS points
between each two, on the cubic Hermite curve through the samples' positions and tangents d3 (2c)
(spacing L_k / (4 (SUBPOINTS + 1)) in segment S_k with the planner's 4 RK4 steps). Each point's
radius is the outer radius of the outermost tube of its segment (at a segment boundary the larger).

One row per point: the smooth minimum over the obstacles, -tau log sum_i exp(-d_i / tau) (shifted
by min_i d_i; tau = SOFTMIN_TEMPERATURE), which is <= min_i d_i (the rows are conservative by at
most tau ln(number of obstacles at about the same distance)), so the row count does not grow with
the scene. The obstacles are:

* ``slots`` primitives (a tier of SLOT_TIERS), each an NLP parameter of SLOT_SIZE numbers (:func:`slot_parameters`): one
  exact distance covers spheres, capsules, boxes and cylinders, the extrusion along local z of a
  rectangle (half sizes e_x, e_y) dilated by a disk (radius r_c), cut at |z| <= e_z and dilated by
  a ball (radius rho): a box is (e, 0, 0), a cylinder (0, 0, h/2, r, 0), a sphere (0, 0, 0, 0, r),
  a capsule (0, 0, h/2, 0, r). The norms carry SMOOTHING inside their square roots: C1 outside
  the box's and cylinder's edges, smooth for spheres and capsules, and never larger than the exact
  distance. Unused slots are parked PARKED metres away (exp(-d / tau) = 0 exactly).
* meshes (``MeshField``): the exact signed distance of ``TriangleMesh.sdf_grid`` interpolated by a
  tricubic B-spline (``ca.Function.bspline``, coefficients by scipy), baked into the NLP (one build
  per mesh shape), its pose an NLP parameter (12 numbers). Outside the grid the distance is that of
  the grid's box plus the spline at the nearest box point, > MESH_MARGIN - 2 spacings there, so
  the rows are inactive for a clearance + radius below ``problem.MAX_MESH_CLEARANCE``.

The rows' derivatives are their own block of each node (:meth:`ClearanceSpec.node_functions`,
the chain rule through the points). The slots of a request are the obstacles nearest the motion
(``avoidance.select``, the scene's spatial index), its bounds radius + clearance and more
(``avoidance``); the planner's post-solve check (``collision.py``) covers every obstacle.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.interpolate import make_interp_spline

from ctcr_planner.model.equations import directors
from ctcr_planner.model.mesh import TriangleMesh
from ctcr_planner.model.primitives import Box, Capsule, Cylinder, Sphere

SLOT_SIZE = 17                 # center (3), rotation columns (9), e_x e_y e_z, r_c, rho
SLOT_TIERS = (1, 4, 16)        # slot counts of the built NLPs (a request takes the smallest >= need)
SUBPOINTS = 3                  # Hermite points between two backbone samples
SOFTMIN_TEMPERATURE = 2e-4     # [m] tau of the smooth minimum over obstacles
SMOOTHING = 1e-5               # [m] inside the square roots of the distance
PARKED = 1e3                   # [m] where unused slots sit
MESH_SPACING = 1e-3            # [m] grid spacing of a mesh's signed-distance B-spline
MESH_MARGIN = 10e-3            # [m] grid margin around the mesh's vertices
POSE_SIZE = 12                 # mesh pose: center (3), rotation columns (9)


def slot_parameters(obstacle) -> np.ndarray:
    """The SLOT_SIZE numbers of a primitive (module docstring)."""
    if isinstance(obstacle, Sphere):
        return _slot(obstacle.center, np.eye(3), (0, 0, 0), 0.0, obstacle.radius)
    if isinstance(obstacle, Capsule):
        axis = obstacle.end - obstacle.start
        length = float(np.linalg.norm(axis))
        frame = _frame_with_z(axis / length if length > 0 else np.array([0.0, 0.0, 1.0]))
        return _slot((obstacle.start + obstacle.end) / 2, frame, (0, 0, length / 2), 0.0,
                     obstacle.radius)
    if isinstance(obstacle, Box):
        return _slot(obstacle.center, obstacle.rotation, obstacle.size / 2, 0.0, 0.0)
    if isinstance(obstacle, Cylinder):
        return _slot(obstacle.center, obstacle.rotation, (0, 0, obstacle.height / 2),
                     obstacle.radius, 0.0)
    raise TypeError(f"no slot for {type(obstacle).__name__}")


def _slot(center, rotation, half_sizes, disk_radius, rounding) -> np.ndarray:
    return np.concatenate([center, np.ravel(rotation, order="F"), half_sizes, [disk_radius, rounding]])


def _frame_with_z(axis: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit ``axis``."""
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(axis, x), axis])


PARKED_SLOT = _slot([PARKED, 0.0, 0.0], np.eye(3), (0, 0, 0), 0.0, 1.0)


def smooth_norm(*components):
    """sqrt(sum c^2 + SMOOTHING^2) - SMOOTHING (<= the norm, error <= SMOOTHING)."""
    return ca.sqrt(sum(c ** 2 for c in components) + SMOOTHING ** 2) - SMOOTHING


def slot_distance(point, slot):
    """Signed distance of a point (3) to the solid of one slot (SLOT_SIZE), module docstring."""
    center, rotation = slot[0:3], ca.reshape(slot[3:12], 3, 3)
    e, disk, rounding = slot[12:15], slot[15], slot[16]
    q = ca.mtimes(rotation.T, point - center)
    a, b = ca.fabs(q[0]) - e[0], ca.fabs(q[1]) - e[1]
    planar = smooth_norm(ca.fmax(a, 0), ca.fmax(b, 0)) + ca.fmin(ca.fmax(a, b), 0) - disk
    axial = ca.fabs(q[2]) - e[2]
    return (smooth_norm(ca.fmax(planar, 0), ca.fmax(axial, 0)) + ca.fmin(ca.fmax(planar, axial), 0)
            - rounding)


def softmin(values):
    """-tau log sum exp(-v / tau), shifted by min v (exact in exact arithmetic), <= min v."""
    lowest = ca.mmin(values)
    return lowest - SOFTMIN_TEMPERATURE * ca.log(ca.sum1(ca.exp(-(values - lowest)
                                                               / SOFTMIN_TEMPERATURE)))


class MeshField:
    """A mesh's signed distance as a tricubic B-spline in its own frame (module docstring);
    one per mesh shape (:func:`mesh_field`)."""

    def __init__(self, mesh: TriangleMesh):
        self.shape_key = mesh.shape_key
        axes, values = mesh.sdf_grid(MESH_SPACING, MESH_MARGIN, MESH_MARGIN)
        coefficients, knots = values, []
        for axis, nodes in enumerate(axes):
            spline = make_interp_spline(nodes, coefficients, k=3, axis=axis)
            coefficients, knots = spline.c, knots + [spline.t]
        # ca.Function.bspline takes the coefficients with the last axis running fastest
        spline = ca.Function.bspline(f"sdf_{self.shape_key}", [list(k) for k in knots],
                                     np.ravel(coefficients, order="C").tolist(), [3, 3, 3], 1, {})
        x = ca.MX.sym("x", 3)
        self.spline = ca.Function(f"mesh_sdf_{self.shape_key}", [x], [spline(x)], {"never_inline": True})
        self.low = np.array([a[0] for a in axes])
        self.high = np.array([a[-1] for a in axes])

    def __eq__(self, other):
        return isinstance(other, MeshField) and other.shape_key == self.shape_key

    def __hash__(self):
        return hash(self.shape_key)

    def distance(self, point, pose):
        """Signed distance of a point (3, base frame) to the mesh at ``pose`` (POSE_SIZE)."""
        q = ca.mtimes(ca.reshape(pose[3:12], 3, 3).T, point - pose[0:3])
        inside = ca.fmin(ca.fmax(q, self.low), self.high)
        outside = q - inside
        return self.spline(inside) + smooth_norm(outside[0], outside[1], outside[2])


@functools.lru_cache(maxsize=8)
def _cached_field(mesh: "_ByKey") -> MeshField:
    return MeshField(mesh.mesh)


class _ByKey:
    """A mesh keyed by its shape (for the field cache)."""

    def __init__(self, mesh: TriangleMesh):
        self.mesh = mesh

    def __hash__(self):
        return hash(self.mesh.shape_key)

    def __eq__(self, other):
        return self.mesh.shape_key == other.mesh.shape_key


def mesh_field(mesh: TriangleMesh) -> MeshField:
    """The process's MeshField of the mesh's shape (built on first use, at most 8 kept)."""
    return _cached_field(_ByKey(mesh))


def mesh_pose(mesh: TriangleMesh) -> np.ndarray:
    return np.concatenate([mesh.center, np.ravel(mesh.rotation, order="F")])


@dataclass(frozen=True)
class ClearanceSpec:
    """What the clearance rows of one built NLP cover: ``slots`` primitives and the mesh
    shapes ``fields`` (their poses are parameters)."""

    slots: int
    fields: tuple = ()

    @property
    def n_parameters(self) -> int:
        return SLOT_SIZE * self.slots + POSE_SIZE * len(self.fields)

    def point_row(self, p, parameters):
        """The clearance row of one point p (3): the smooth minimum of its obstacle distances."""
        slots = ca.reshape(parameters[:SLOT_SIZE * self.slots], SLOT_SIZE, self.slots)
        poses = ca.reshape(parameters[SLOT_SIZE * self.slots:], POSE_SIZE, len(self.fields))
        distances = ([slot_distance(p, slots[:, i]) for i in range(self.slots)]
                     + [field.distance(p, poses[:, i]) for i, field in enumerate(self.fields)])
        return softmin(ca.vertcat(*distances))

    def node_functions(self, model, nz: int, n_global: int, obstacles: slice):
        """Functions of one time node, z = [y; vec(X)] and the global parameters (whose slice
        ``obstacles`` holds this spec's): rows (z, p) -> the rows of the points (P), jacobian
        (z, p) -> (the rows, P x nz: IPOPT's Jacobian callback returns g as well) and hessian (z, p, mu) -> the Hessian of mu . rows (nz x nz), exact by
        the chain rule through the points p_j(z): sum_j mu_j (J_j' H_j J_j + sum_a g_ja
        d2p_ja/dz2), g_j and H_j the row's gradient and Hessian in p (3 x 3), so that the
        obstacles' distances (the mesh B-splines above all) are differentiated in 3 variables
        only, not along every direction of z."""
        n = model.n_tubes
        z, p_global = ca.SX.sym("z", nz), ca.SX.sym("p_global", n_global)
        X = ca.reshape(z[2 * n:], model.nx, model.n_nodes)
        points = backbone_points(model.backbone_expressions(X, z[:2 * n], model.params))
        count = points.shape[1]
        p, parameters = ca.SX.sym("p", 3), ca.SX.sym("obstacles", self.n_parameters)
        row = self.point_row(p, parameters)
        local = ca.Function("clearance_point", [p, parameters],
                            [row, ca.gradient(row, p), ca.hessian(row, p)[0]])
        values, gradients, hessians = local.map(count)(points, p_global[obstacles])
        jacobian_points = ca.jacobian(ca.vec(points), z)                       # 3P x nz
        selection = ca.diagcat(*[gradients[:, j].T for j in range(count)])     # P x 3P
        mu, weights = ca.SX.sym("mu", count), ca.SX.sym("c", 3 * count)
        curvature = ca.Function("clearance_point_curvature", [z, weights],
                                [ca.hessian(ca.dot(weights, ca.vec(points)), z)[0]])
        local_hessians = ca.diagcat(*[mu[j] * hessians[:, 3 * j:3 * j + 3] for j in range(count)])
        hessian = (ca.mtimes([jacobian_points.T, local_hessians, jacobian_points])
                   + curvature(z, ca.vec(gradients * ca.repmat(mu.T, 3, 1))))
        return (ca.Function("clearance_rows", [z, p_global], [values.T]),
                ca.Function("clearance_jac", [z, p_global],
                            [values.T, ca.mtimes(selection, jacobian_points)]),
                ca.Function("clearance_hess", [z, p_global, mu], [hessian]))

    def pack(self, primitives: list, meshes: list) -> np.ndarray:
        """The parameter values for these primitives (at most ``slots``, the rest parked) and
        meshes (one per field, in order)."""
        slots = [slot_parameters(o) for o in primitives]
        slots += [PARKED_SLOT] * (self.slots - len(slots))
        poses = [mesh_pose(m) for m in meshes]
        return np.concatenate(slots + poses) if slots or poses else np.zeros(0)


def point_count(n_samples: int) -> int:
    """Points of :func:`backbone_points` for a backbone of ``n_samples`` samples."""
    return n_samples + SUBPOINTS * (n_samples - 1)


def backbone_points(backbone: dict):
    """3 x P: the samples and SUBPOINTS cubic Hermite points between each two (module docstring)."""
    r, q, s = backbone["r"], backbone["q"], backbone["s"]
    tangents = [directors(q[:, j])[2] for j in range(r.shape[1])]
    columns = [r[:, 0]]
    for j in range(r.shape[1] - 1):
        h = s[j + 1] - s[j]
        for tau in np.arange(1, SUBPOINTS + 1) / (SUBPOINTS + 1):
            columns.append((2 * tau**3 - 3 * tau**2 + 1) * r[:, j] + (tau**3 - 2 * tau**2 + tau) * h
                           * tangents[j] + (3 * tau**2 - 2 * tau**3) * r[:, j + 1]
                           + (tau**3 - tau**2) * h * tangents[j + 1])
        columns.append(r[:, j + 1])
    return ca.horzcat(*columns)


def point_arclengths(sample_arclengths) -> np.ndarray:
    """The arclengths of the points of :func:`backbone_points` (numeric, from the samples')."""
    s = np.asarray(sample_arclengths, float)
    tau = np.arange(SUBPOINTS + 1) / (SUBPOINTS + 1)
    inner = (s[:-1, None] + tau[None, :] * np.diff(s)[:, None]).ravel()
    return np.concatenate([inner, s[-1:]])


def point_radii(robot, n_samples: int) -> np.ndarray:
    """The surface radius of each point of :func:`backbone_points`: the outer radius of the
    outermost tube of its segment (samples at a segment boundary: the larger); samples are
    spread evenly over the N segments, base first."""
    per_segment = (n_samples - 1) // robot.n_tubes
    intervals = robot.outer_radii[::-1][np.arange(n_samples - 1) // per_segment]
    samples = np.maximum(np.concatenate([intervals[:1], intervals]),
                         np.concatenate([intervals, intervals[-1:]]))
    radii = [samples[0]]
    for j, radius in enumerate(intervals):
        radii += [radius] * SUBPOINTS + [samples[j + 1]]
    return np.array(radii)
