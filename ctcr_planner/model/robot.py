"""Tube and robot description (paper section 2, Table 1), read from YAML in SI units.

YAML layout (SI: N m^2, 1/m, m; tube 1 innermost and longest first)::

    name: table1
    tubes:
      - {K11: 1.0e-2, K33: 7.6923076923076923e-3, precurvature: [5.0, 0.0, 0.0], max_length: 0.33,
         outer_radius: 0.8e-3}
      - ...

``outer_radius`` [m] (optional, default 0: the backbone is a line) is the tube's outer radius;
the robot's surface at arclength s is the outer radius of the outermost tube present there
(:meth:`Robot.surface_radii`), which is what obstacle clearance is measured from. Radii must
grow outward (tube k + 1 encloses tube k) or all be 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml


@dataclass(frozen=True)
class Tube:
    """One tube: stiffness K = diag(K11, K11, K33) [N m^2], precurvature u_hat [1/m], max length
    [m], outer radius [m] (0: not given)."""

    K11: float
    K33: float
    precurvature: tuple[float, float, float]
    max_length: float
    outer_radius: float = 0.0

    def __post_init__(self):
        if not (self.K11 > 0 and self.K33 > 0 and self.max_length > 0):
            raise ValueError(f"tube needs K11, K33, max_length > 0, got {self}")
        if not (np.isfinite(self.outer_radius) and self.outer_radius >= 0):
            raise ValueError(f"tube outer_radius must be finite and >= 0, got {self.outer_radius}")
        if len(self.precurvature) != 3 or not np.all(np.isfinite(self.precurvature)):
            raise ValueError(f"precurvature must be 3 finite numbers, got {self.precurvature}")


@dataclass(frozen=True)
class Robot:
    """N concentric tubes, ``tubes[0]`` is tube 1 (innermost, longest)."""

    tubes: tuple[Tube, ...]
    name: str = ""

    def __post_init__(self):
        if len(self.tubes) < 1:
            raise ValueError("a robot needs at least one tube")
        radii = self.outer_radii
        if np.any(radii > 0) and not (radii[0] > 0 and np.all(np.diff(radii) > 0)):
            raise ValueError(f"tube outer radii must grow outward (tube k + 1 encloses tube k) "
                             f"or all be 0, got {radii.tolist()} m")

    @property
    def n_tubes(self) -> int:
        return len(self.tubes)

    @property
    def max_lengths(self) -> np.ndarray:
        return np.array([t.max_length for t in self.tubes])

    @property
    def outer_radii(self) -> np.ndarray:
        return np.array([t.outer_radius for t in self.tubes])

    def surface_radii(self, s, L) -> np.ndarray:
        """The robot's surface radius at arclengths ``s`` for segment lengths L: the outer radius
        of the outermost tube k present, s <= l_k = L_k + ... + L_N (at a segment end the tube
        that ends there counts)."""
        exposed = np.cumsum(np.asarray(L, float)[::-1])[::-1]          # l_1 >= ... >= l_N
        present = np.asarray(s, float)[..., None] <= exposed + 1e-12   # tube k present at s
        outermost = self.n_tubes - 1 - np.argmax(present[..., ::-1], axis=-1)
        return self.outer_radii[outermost]

    def params(self) -> np.ndarray:
        """Numeric parameter vector p = [K11_1..K11_N, K33_1..K33_N, u_hat_1 (3), ..., u_hat_N (3)]."""
        return np.concatenate([[t.K11 for t in self.tubes], [t.K33 for t in self.tubes],
                               np.ravel([t.precurvature for t in self.tubes])])

    def length_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Length bounds (9) as implemented: ``A @ L <= ub`` with A of shape (2N, N), ub (2N,).

        Rows 0..N-1 are ``-L_k <= 0`` (L_k >= 0); rows N..2N-1 are
        ``l_k = sum_{i>=k} L_i <= max_length_k`` (tube k's exposed length cannot exceed the tube),
        i.e. the upper-triangular matrix of ones against Table 1's maximum lengths.
        """
        n = self.n_tubes
        A = np.vstack([-np.eye(n), np.triu(np.ones((n, n)))])
        ub = np.concatenate([np.zeros(n), self.max_lengths])
        return A, ub

    def lengths_feasible(self, L, tol: float = 0.0) -> bool:
        """True if the segment lengths L satisfy :meth:`length_bounds` up to ``tol`` [m]."""
        A, ub = self.length_bounds()
        return bool(np.all(A @ np.asarray(L, float) <= ub + tol))


def sample_configurations(robot: Robot, count: int, rng: np.random.Generator,
                          near_limit_share: float = 0.25, max_rotation: float = 2 * np.pi) -> np.ndarray:
    """``count`` random controls y = [L, theta] (count x 2N) over the whole joint space: lengths
    uniform in the bounds (9) (rejection sampling), a share of them scaled up until one exposed
    length l_k is at 95-100 % of its maximum, rotations uniform in [-max_rotation, max_rotation].
    For benchmarks and tests of requests users send (bench/reach.py)."""
    n, A, ub = robot.n_tubes, *robot.length_bounds()
    samples = []
    while len(samples) < count:
        L = rng.uniform(0.0, robot.max_lengths)
        if not robot.lengths_feasible(L):
            continue
        if rng.uniform() < near_limit_share:
            L *= rng.uniform(0.95, 1.0) * np.min(ub[n:] / np.maximum(A[n:] @ L, 1e-12))
        samples.append(np.concatenate([L, rng.uniform(-max_rotation, max_rotation, n)]))
    return np.array(samples)


def sample_points_beyond(count: int, rng: np.random.Generator, nearest: float,
                         farthest: float) -> np.ndarray:
    """``count`` random points (count x 3) in directions of the upper half space (z >= 0) at
    ``nearest``-``farthest`` m from the base: targets outside the workspace of a robot whose
    tube 1 is shorter than ``nearest`` (bench/reach.py --outside and its tests)."""
    directions = rng.standard_normal((count, 3))
    directions[:, 2] = np.abs(directions[:, 2])
    distances = rng.uniform(nearest, farthest, (count, 1))
    return directions / np.linalg.norm(directions, axis=1, keepdims=True) * distances


def load_robot(path: str | Path) -> Robot:
    """Read a robot YAML file (SI units, see module docstring)."""
    data = yaml.safe_load(Path(path).read_text())
    try:
        tubes = tuple(Tube(K11=float(t["K11"]), K33=float(t["K33"]),
                           precurvature=tuple(float(c) for c in t["precurvature"]),
                           max_length=float(t["max_length"]),
                           outer_radius=float(t.get("outer_radius", 0.0))) for t in data["tubes"])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"{path}: malformed robot description ({exc!r})") from exc
    return Robot(tubes=tubes, name=str(data.get("name", Path(path).stem)))
