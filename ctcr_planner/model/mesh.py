"""Triangle-mesh obstacles: exact point-triangle distance, inside test, signed-distance grid.
Numpy and scipy only (the independent reference of the planner's clearance check).

A :class:`TriangleMesh` is given by vertices in its own frame, triangles (vertex indices) and a
pose (center, quaternion (x, y, z, w)). ``closed`` meshes (every edge shared by exactly two
triangles) bound a solid: their distance is signed (negative inside); an open mesh (a surface) has
the unsigned distance to its triangles.

* distance: exact closest point on each candidate triangle (Ericson, Real-Time Collision
  Detection, 5.1.5), candidates from a k-d tree of the triangle centroids: the closest triangle's
  centroid lies within d_ub + r_max of the point, d_ub the distance to the triangles of the
  nearest centroids and r_max the largest centroid-to-vertex distance.
* inside (closed meshes): parity of the crossings of a ray from the point, with the triangles
  binned across it. The ray's direction is RAY_DIRECTION, a generic one: along a coordinate axis,
  rays from grid nodes would run through the edges and vertices of meshes built on the same grid
  (a ray through an edge or vertex exactly may miscount; that has measure zero).
* :meth:`TriangleMesh.sdf_grid`: exact signed distances at the nodes of a regular grid in the
  mesh frame, clipped to +-band: the data of the planner's B-spline (``ocp/clearance.py``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .primitives import finite_vector, rotation_matrix

NEAREST_CENTROIDS = 8
# The ray's frame: its third axis is the ray direction (Euler angles of no particular meaning).
RAY_FRAME = np.linalg.qr(np.array([[0.9313, -0.2881, 0.2228], [0.3118, 0.9467, -0.0812],
                                   [-0.1875, 0.1440, 0.9716]]))[0]
CHUNK = 2048   # points per vectorised batch of the exact candidate distances


def closest_points_on_triangles(p, a, b, c) -> np.ndarray:
    """Closest points (n, 3) of triangles (a, b, c) to points p, all (n, 3) (Ericson 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_face, w_face = vb / denom, vc / denom
        v_ab = d1 / (d1 - d3)
        w_ac = d2 / (d2 - d6)
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    face = a + v_face[:, None] * ab + w_face[:, None] * ac
    regions = [  # first match wins, as in Ericson's sequence of tests
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + v_ab[:, None] * ab),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + w_ac[:, None] * ac),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + w_bc[:, None] * (c - b)),
    ]
    result = face
    for mask, point in reversed(regions):
        result = np.where(mask[:, None], point, result)
    return result


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """Vertices (V, 3) [m] in the mesh frame, triangles (T, 3) vertex indices, pose (center,
    orientation (x, y, z, w)). Validated: finite, at least one triangle, indices in range, no
    triangle of zero area. ``shape_key``: a digest of vertices and triangles (not the pose), the
    same for meshes of one shape."""

    vertices: np.ndarray
    triangles: np.ndarray
    center: np.ndarray = (0.0, 0.0, 0.0)
    orientation: np.ndarray = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self):
        vertices = np.asarray(self.vertices, dtype=float)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 3:
            raise ValueError(f"mesh vertices: expected shape (V >= 3, 3), got {vertices.shape}")
        if not np.all(np.isfinite(vertices)):
            raise ValueError("mesh vertices: contain NaN or inf")
        triangles = np.asarray(self.triangles)
        if triangles.size == 0:
            raise ValueError("mesh triangles: empty mesh (no triangles)")
        if (triangles.ndim != 2 or triangles.shape[1] != 3
                or not np.issubdtype(triangles.dtype, np.integer)):
            raise ValueError(f"mesh triangles: expected integer indices of shape (T, 3), got "
                             f"{triangles.dtype} {triangles.shape}")
        if triangles.min() < 0 or triangles.max() >= len(vertices):
            raise ValueError(f"mesh triangles: vertex index out of range 0..{len(vertices) - 1}")
        a, b, c = (vertices[triangles[:, i]] for i in range(3))
        areas = np.linalg.norm(np.cross(b - a, c - a), axis=1) / 2
        scale = float(np.ptp(vertices, axis=0).max())
        if not np.all(areas > 1e-12 * scale ** 2):
            raise ValueError(f"mesh triangles: {int(np.sum(~(areas > 1e-12 * scale ** 2)))} "
                             "triangle(s) of zero area (degenerate)")
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "triangles", triangles.astype(np.int64))
        object.__setattr__(self, "center", finite_vector("mesh center", self.center))
        object.__setattr__(self, "orientation", finite_vector("mesh orientation", self.orientation, 4))
        object.__setattr__(self, "rotation", rotation_matrix("mesh orientation", self.orientation))
        corners = np.stack([a, b, c], axis=1)
        centroids = corners.mean(axis=1)
        object.__setattr__(self, "_corners", corners)
        object.__setattr__(self, "_tree", cKDTree(centroids))
        object.__setattr__(self, "_reach", float(np.linalg.norm(corners - centroids[:, None],
                                                                 axis=2).max()))
        edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                        triangles[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        object.__setattr__(self, "closed", bool(np.all(counts == 2)))
        object.__setattr__(self, "_bins", _TriangleBins(corners))
        digest = hashlib.sha256(self.vertices.tobytes() + self.triangles.tobytes())
        object.__setattr__(self, "shape_key", digest.hexdigest()[:16])

    def to_local(self, points) -> np.ndarray:
        """Points (P, 3) of the base frame in the mesh frame."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        return (points - self.center) @ self.rotation

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        low, high = self.vertices.min(axis=0), self.vertices.max(axis=0)
        middle = (low + high) / 2
        radius = float(np.linalg.norm(self.vertices - middle, axis=1).max())
        return self.center + self.rotation @ middle, radius

    def signed_distance(self, points, cutoff: float = np.inf) -> np.ndarray:
        """Distance of points (P, 3) of the base frame to the mesh, negative inside a closed
        one: exact where its magnitude is below ``cutoff``, else a value >= cutoff (outside)."""
        local = self.to_local(points)
        inside = self.contains_local(local) if self.closed else np.zeros(len(local), bool)
        distance = self._unsigned_local(local, np.where(inside, np.inf, cutoff))
        return np.where(inside, -distance, distance)

    def contains_local(self, local: np.ndarray) -> np.ndarray:
        """True for the points (mesh frame) inside a closed mesh (ray parity, module docstring)."""
        return self._bins.crossings_above(local) % 2 == 1

    def _unsigned_local(self, local: np.ndarray, cutoff) -> np.ndarray:
        """Exact distance to the nearest triangle where it is below ``cutoff`` (per point),
        else a lower bound >= cutoff."""
        k = min(NEAREST_CENTROIDS, len(self.triangles))
        nearest, index = self._tree.query(local, k=k)
        nearest, index = nearest.reshape(len(local), k), index.reshape(len(local), k)
        upper = self._distances(np.repeat(local, k, axis=0), index.ravel()).reshape(-1, k).min(axis=1)
        lower = np.maximum(nearest[:, 0] - self._reach, 0.0)
        result = np.where(lower >= cutoff, lower, upper)
        todo = np.flatnonzero((lower < cutoff) & (lower < upper))
        for chunk in np.array_split(todo, max(1, todo.size // CHUNK)) if todo.size else ():
            lists = self._tree.query_ball_point(local[chunk], upper[chunk] + self._reach)
            owners = np.repeat(chunk, [len(c) for c in lists])
            candidates = np.concatenate([np.asarray(c, dtype=np.int64) for c in lists])
            best = np.full(len(local), np.inf)
            np.minimum.at(best, owners, self._distances(local[owners], candidates))
            result[chunk] = np.minimum(result[chunk], best[chunk])
        return result

    def _distances(self, points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
        a, b, c = (self._corners[triangles, i] for i in range(3))
        return np.linalg.norm(points - closest_points_on_triangles(points, a, b, c), axis=1)

    def sdf_grid(self, spacing: float, margin: float, band: float):
        """(axes, values): grid axes (3 arrays, mesh frame) covering the vertices' box plus
        ``margin``, at most ``spacing`` apart, and the exact signed distances at the nodes
        (indexing 'ij'), clipped to [-band, band]."""
        low, high = self.vertices.min(axis=0) - margin, self.vertices.max(axis=0) + margin
        axes = [np.linspace(lo, hi, int(np.ceil((hi - lo) / spacing)) + 1) for lo, hi in zip(low, high)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        inside = self.contains_local(nodes) if self.closed else np.zeros(len(nodes), bool)
        distance = self._unsigned_local(nodes, band)
        values = np.clip(np.where(inside, -distance, distance), -band, band)
        return axes, values.reshape([len(a) for a in axes])


class _TriangleBins:
    """Triangles binned by their bounding boxes across the ray (in RAY_FRAME, the ray along its
    third axis), for ray crossings."""

    def __init__(self, corners: np.ndarray):
        corners = corners @ RAY_FRAME
        self.corners = corners
        self.low = corners[:, :, :2].min(axis=(0, 1))
        span = np.maximum(corners[:, :, :2].max(axis=(0, 1)) - self.low, 1e-300)
        self.count = max(1, int(np.sqrt(len(corners) / 4)))
        self.size = span / self.count
        lo = self._cell(corners[:, :, :2].min(axis=1))
        hi = self._cell(corners[:, :, :2].max(axis=1))
        self.members: dict[tuple[int, int], list[int]] = {}
        for t, ((i0, j0), (i1, j1)) in enumerate(zip(lo, hi)):
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    self.members.setdefault((i, j), []).append(t)

    def _cell(self, xy: np.ndarray) -> np.ndarray:
        return np.clip(((xy - self.low) / self.size).astype(int), 0, self.count - 1)

    def crossings_above(self, points: np.ndarray) -> np.ndarray:
        """How many triangles the ray from each point crosses."""
        points = points @ RAY_FRAME
        counts = np.zeros(len(points), dtype=np.int64)
        cells = self._cell(points[:, :2])
        keys = cells[:, 0] * self.count + cells[:, 1]
        for key in np.unique(keys):
            members = self.members.get((int(key) // self.count, int(key) % self.count))
            if not members:
                continue
            rows = np.flatnonzero(keys == key)
            counts[rows] = _ray_crossings(points[rows], self.corners[members])
        return counts


def _ray_crossings(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Crossings of the +z rays from points (P, 3) with triangles (T, 3, 3): the point's x-y
    inside the triangle's projection (half-open barycentric test) and the hit above the point."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    p = points[:, None, :2]
    v0, v1 = (b - a)[None, :, :2], (c - a)[None, :, :2]
    v2 = p - a[None, :, :2]
    det = v0[..., 0] * v1[..., 1] - v0[..., 1] * v1[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):   # det = 0: edge-on triangles, no hit
        u = (v2[..., 0] * v1[..., 1] - v2[..., 1] * v1[..., 0]) / det
        v = (v0[..., 0] * v2[..., 1] - v0[..., 1] * v2[..., 0]) / det
        hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v < 1)
        z = a[None, :, 2] + u * (b - a)[None, :, 2] + v * (c - a)[None, :, 2]
        return np.sum(hit & (z > points[:, None, 2]), axis=1)


def load_obj(path, center=(0.0, 0.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0),
             scale: float = 1.0) -> TriangleMesh:
    """A TriangleMesh from a Wavefront OBJ file (``v`` and ``f`` lines; polygons fanned into
    triangles; vertex coordinates times ``scale`` [m per file unit])."""
    vertices, faces = [], []
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        try:
            if fields[0] == "v":
                vertices.append([float(x) for x in fields[1:4]])
            elif fields[0] == "f":
                corners = [int(f.split("/")[0]) for f in fields[1:]]
                corners = [c - 1 if c > 0 else len(vertices) + c for c in corners]
                faces += [[corners[0], corners[i], corners[i + 1]] for i in range(1, len(corners) - 1)]
        except (ValueError, IndexError) as exc:
            raise ValueError(f"{path}:{number}: malformed OBJ line {line!r}") from exc
    return TriangleMesh(np.asarray(vertices, float).reshape(-1, 3) * scale,
                        np.asarray(faces, dtype=np.int64).reshape(-1, 3), center, orientation)
