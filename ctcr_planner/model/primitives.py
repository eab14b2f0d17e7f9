"""Solid primitives of the robot's scene, with exact signed distances. No ROS, no CasADi: with
``mesh.py`` the independent reference of the planner's clearance check (``scene.py`` holds them).

Primitives (SI, positions in the robot's base frame, quaternions (x, y, z, w), w scalar):

* :class:`Sphere` (center, radius);
* :class:`Capsule` (start, end, radius): the points within ``radius`` of the segment;
* :class:`Box` (center, size = full edge lengths along its local x, y, z, orientation);
* :class:`Cylinder` (center, radius, height along its local z, orientation), flat caps;
* :class:`~ctcr_planner.model.mesh.TriangleMesh` (``mesh.py``).

``signed_distance(points)`` is the exact Euclidean signed distance (negative inside). Every
constructor validates its data (finite numbers, positive sizes, a non-zero quaternion) and raises
ValueError naming the field. ``bounding_sphere()`` -> (center, radius) encloses the solid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

QUATERNION_NORM_TOLERANCE = 1e-3   # |q| may be this far from 1 (then normalised), else rejected


def finite_vector(name: str, value, size: int = 3) -> np.ndarray:
    """``value`` as a finite float array of ``size`` entries (ValueError naming ``name``)."""
    try:
        array = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: not numeric ({exc})") from exc
    if array.size != size:
        raise ValueError(f"{name}: expected {size} numbers, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: contains NaN or inf: {array.tolist()}")
    return array


def positive(name: str, value) -> float:
    """``value`` as a finite number > 0 (ValueError naming ``name``)."""
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: not a number ({value!r})") from exc
    if not (np.isfinite(number) and number > 0):
        raise ValueError(f"{name}: must be finite and > 0, got {number}")
    return number


def rotation_matrix(name: str, quaternion) -> np.ndarray:
    """The rotation matrix (columns: the local axes in the base frame) of a quaternion (x, y, z,
    w); normalised if within QUATERNION_NORM_TOLERANCE of unit length, else ValueError."""
    x, y, z, w = q = finite_vector(name, quaternion, 4)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise ValueError(f"{name}: not a unit quaternion (norm {norm:.6g})")
    x, y, z, w = q / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _points(points) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    return points.reshape(1, 3) if points.shape == (3,) else points


def box_signed_distance(local, half_sizes) -> np.ndarray:
    """Signed distance of points (P, 3), in the box's frame, to the box |x_i| <= half_sizes_i."""
    q = np.abs(local) - half_sizes
    return (np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0))


@dataclass(frozen=True, eq=False)
class Sphere:
    center: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", finite_vector("sphere center", self.center))
        object.__setattr__(self, "radius", positive("sphere radius", self.radius))

    def signed_distance(self, points) -> np.ndarray:
        return np.linalg.norm(_points(points) - self.center, axis=1) - self.radius

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return self.center, self.radius


@dataclass(frozen=True, eq=False)
class Capsule:
    """The points within ``radius`` of the segment from ``start`` to ``end`` (equal: a sphere)."""

    start: np.ndarray
    end: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "start", finite_vector("capsule start", self.start))
        object.__setattr__(self, "end", finite_vector("capsule end", self.end))
        object.__setattr__(self, "radius", positive("capsule radius", self.radius))

    def signed_distance(self, points) -> np.ndarray:
        points = _points(points)
        axis = self.end - self.start
        length2 = float(axis @ axis)
        t = (np.zeros(len(points)) if length2 == 0.0
             else np.clip((points - self.start) @ axis / length2, 0.0, 1.0))
        return np.linalg.norm(points - (self.start + t[:, None] * axis), axis=1) - self.radius

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return (self.start + self.end) / 2, np.linalg.norm(self.end - self.start) / 2 + self.radius


@dataclass(frozen=True, eq=False)
class Box:
    """A box of edge lengths ``size`` (local x, y, z) centred at ``center``, turned by ``orientation``."""

    center: np.ndarray
    size: np.ndarray
    orientation: np.ndarray = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "center", finite_vector("box center", self.center))
        size = finite_vector("box size", self.size)
        for axis, edge in zip("xyz", size):
            positive(f"box size {axis}", edge)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "orientation", finite_vector("box orientation", self.orientation, 4))
        object.__setattr__(self, "rotation", rotation_matrix("box orientation", self.orientation))

    def signed_distance(self, points) -> np.ndarray:
        local = (_points(points) - self.center) @ self.rotation
        return box_signed_distance(local, self.size / 2)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return self.center, float(np.linalg.norm(self.size)) / 2


@dataclass(frozen=True, eq=False)
class Cylinder:
    """A solid cylinder of ``radius`` and ``height`` along its local z axis, flat caps."""

    center: np.ndarray
    radius: float
    height: float
    orientation: np.ndarray = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "center", finite_vector("cylinder center", self.center))
        object.__setattr__(self, "radius", positive("cylinder radius", self.radius))
        object.__setattr__(self, "height", positive("cylinder height", self.height))
        object.__setattr__(self, "orientation",
                           finite_vector("cylinder orientation", self.orientation, 4))
        object.__setattr__(self, "rotation", rotation_matrix("cylinder orientation", self.orientation))

    def signed_distance(self, points) -> np.ndarray:
        local = (_points(points) - self.center) @ self.rotation
        q = np.column_stack([np.hypot(local[:, 0], local[:, 1]) - self.radius,
                             np.abs(local[:, 2]) - self.height / 2])
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        return self.center, float(np.hypot(self.radius, self.height / 2))


PRIMITIVES = (Sphere, Capsule, Box, Cylinder)
