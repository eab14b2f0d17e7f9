"""The robot's scene: a validated list of obstacles (``primitives.py``, ``mesh.py``) with a spatial
index, the exact clearance of a set of points, and the scene of a configuration file. No ROS.

:meth:`Scene.clearance` visits the obstacles in the order of a lower bound of their distance
(bounding sphere against a k-d tree of the points) and stops when the bound exceeds the best
clearance found, so a scene of 1000 primitives costs little more than one of 10.

Configuration (example files' ``scene:`` key; lengths in the file's length unit)::

    scene:
      - {type: sphere, center: [x, y, z], radius: r}
      - {type: capsule, start: [..], end: [..], radius: r}
      - {type: box, center: [..], size: [sx, sy, sz], orientation: [qx, qy, qz, qw]}
      - {type: cylinder, center: [..], radius: r, height: h, orientation: [..]}
      - {type: mesh, file: ../meshes/bent_vessel.obj, scale: 0.001, center: [..], orientation: [..]}

``orientation`` defaults to the identity; a mesh's ``scale`` is metres per OBJ unit (the file's
length unit does not apply to its vertices), its ``file`` relative to the configuration file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .mesh import TriangleMesh, load_obj
from .primitives import PRIMITIVES, Box, Capsule, Cylinder, Sphere

IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass
class Clearance:
    """The smallest clearance d(p) - radius(p) of a set of points: its ``value`` [m] (inf in an
    empty scene), the ``obstacle`` and ``point`` indices where it occurs (-1 if none)."""

    value: float
    obstacle: int = -1
    point: int = -1


class Scene:
    """The obstacles of a scene (primitives and meshes), validated, with a spatial index.

    ``clearance(points, radii)`` -> :class:`Clearance`, exact (module docstring); ``near(points,
    margin)``: indices of the obstacles that may come within ``margin`` of the points.
    """

    def __init__(self, obstacles=()):
        self.obstacles = tuple(obstacles)
        for i, obstacle in enumerate(self.obstacles):
            if not isinstance(obstacle, (*PRIMITIVES, TriangleMesh)):
                raise ValueError(f"obstacle {i}: unknown obstacle type {type(obstacle).__name__}")
        spheres = [o.bounding_sphere() for o in self.obstacles]
        self._centers = np.array([c for c, _ in spheres]).reshape(-1, 3)
        self._bounds = np.array([r for _, r in spheres])

    def __len__(self) -> int:
        return len(self.obstacles)

    @property
    def meshes(self) -> list[TriangleMesh]:
        return [o for o in self.obstacles if isinstance(o, TriangleMesh)]

    def lower_bounds(self, points) -> np.ndarray:
        """For each obstacle, a lower bound of its signed distance to the nearest point."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        if not len(points) or not len(self):
            return np.full(len(self), np.inf)
        nearest, _ = cKDTree(points).query(self._centers)
        return nearest - self._bounds

    def near(self, points, margin: float) -> np.ndarray:
        """Indices of the obstacles whose bounding sphere comes within ``margin`` of a point."""
        return np.flatnonzero(self.lower_bounds(points) < margin)

    def clearance(self, points, radii) -> Clearance:
        """The exact smallest d(p) - radius(p) over the points and obstacles (module docstring)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        radii = np.broadcast_to(np.asarray(radii, dtype=float), (len(points),))
        best = Clearance(np.inf)
        bounds = self.lower_bounds(points) - (radii.max() if len(points) else 0.0)
        for i in np.argsort(bounds, kind="stable"):
            if bounds[i] >= best.value:
                break
            obstacle = self.obstacles[i]
            distances = (obstacle.signed_distance(points, cutoff=best.value + radii.max())
                         if isinstance(obstacle, TriangleMesh) else obstacle.signed_distance(points))
            values = distances - radii
            j = int(np.argmin(values))
            if values[j] < best.value:
                best = Clearance(float(values[j]), int(i), j)
        return best


def scene_from_config(entries, unit: float = 1.0, base_dir=None) -> Scene:
    """The Scene of a configuration list (module docstring); lengths times ``unit`` [m]. Raises
    ValueError naming the entry for unknown types, missing keys and invalid values."""
    if entries is None:
        return Scene()
    if not isinstance(entries, (list, tuple)):
        raise ValueError(f"scene: expected a list of obstacles, got {type(entries).__name__}")
    obstacles = []
    for i, entry in enumerate(entries):
        try:
            obstacles.append(_obstacle(entry, float(unit), Path(base_dir or ".")))
        except (KeyError, TypeError, ValueError, OSError) as exc:
            raise ValueError(f"scene entry {i}: {exc}") from exc
    return Scene(obstacles)


def _obstacle(entry: dict, unit: float, base_dir: Path):
    if not isinstance(entry, dict):
        raise TypeError(f"expected a mapping with a 'type', got {entry!r}")
    kind = entry.get("type")

    def length(key):
        return np.asarray(entry[key], dtype=float) * unit

    orientation = entry.get("orientation", IDENTITY)
    if kind == "sphere":
        return Sphere(length("center"), length("radius"))
    if kind == "capsule":
        return Capsule(length("start"), length("end"), length("radius"))
    if kind == "box":
        return Box(length("center"), length("size"), orientation)
    if kind == "cylinder":
        return Cylinder(length("center"), length("radius"), length("height"), orientation)
    if kind == "mesh":
        return load_obj(base_dir / entry["file"], length("center") if "center" in entry else
                        np.zeros(3), orientation, float(entry.get("scale", 1.0)))
    raise ValueError(f"unknown obstacle type {kind!r} (sphere, capsule, box, cylinder, mesh)")
