"""The post-solve clearance check of a plan (issue 21), independent of the NLP's clearance rows.
No ROS.

The interpolated motion y(t) (piecewise linear between the nodes, eq. 18) is sampled at
CHECK_POINTS_PER_INTERVAL points per interval (the nodes included); at each, the backbone comes
from the stand-alone forward kinematics (warm-started along the motion; the nodes' verified
backbones at the nodes), is densified to at most CHECK_SPACING between points along s (cubic
Hermite through the samples' positions and tangents, the tangents by scipy's rotation of the
sample quaternions), and each point's clearance d(p) - surface radius(s) is the scene's exact
distance (``model/scene.py``: exact primitives, exact point-triangle distance for meshes). The
result is the smallest clearance over the whole motion and where it occurs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ctcr_planner.model import Backbone, KinematicsError, KinematicsModel, Robot
from ctcr_planner.model.scene import Scene

CHECK_POINTS_PER_INTERVAL = 10
CHECK_SPACING = 1e-3    # [m] between checked points along the backbone


@dataclass
class MotionClearance:
    """The smallest clearance [m] of a motion, the pseudo-time t and arclength s [m] where it
    occurs and the obstacle index (-1: empty scene, value inf)."""

    value: float
    t: float = float("nan")
    s: float = float("nan")
    obstacle: int = -1


def surface_points(robot: Robot, backbone: Backbone, spacing: float = CHECK_SPACING):
    """(points (P, 3), arclengths (P,), surface radii (P,)) of a backbone densified to at most
    ``spacing`` apart (module docstring)."""
    s, r = backbone.s, backbone.r
    tangents = Rotation.from_quat(backbone.q).apply([0.0, 0.0, 1.0])
    points, arclengths = [r[:1]], [s[:1]]
    for j in range(len(s) - 1):
        h = s[j + 1] - s[j]
        n = max(1, int(np.ceil(h / spacing)))
        tau = (np.arange(1, n + 1) / n)[:, None]
        points.append((2 * tau**3 - 3 * tau**2 + 1) * r[j] + (tau**3 - 2 * tau**2 + tau) * h * tangents[j]
                      + (3 * tau**2 - 2 * tau**3) * r[j + 1] + (tau**3 - tau**2) * h * tangents[j + 1])
        arclengths.append(s[j] + tau[:, 0] * h)
    arclengths = np.concatenate(arclengths)
    L = backbone.y[:robot.n_tubes]
    return np.vstack(points), arclengths, robot.surface_radii(arclengths, L)


def backbone_clearance(robot: Robot, scene: Scene, backbone: Backbone, t: float = 0.0) -> MotionClearance:
    """The smallest clearance of one backbone (module docstring)."""
    points, arclengths, radii = surface_points(robot, backbone)
    found = scene.clearance(points, radii)
    if found.obstacle < 0:
        return MotionClearance(np.inf)
    return MotionClearance(found.value, t, float(arclengths[found.point]), found.obstacle)


def motion_clearance(model: KinematicsModel, scene: Scene, times, controls, backbones,
                     threshold: float = 0.0, per_interval: int = CHECK_POINTS_PER_INTERVAL):
    """(the smallest clearance over the interpolated motion, the sampled backbones' smallest
    clearances below ``threshold``), module docstring; ``backbones`` are the verified node
    backbones. Raises KinematicsError where the forward kinematics fails between the nodes."""
    robot = model.robot
    sampled = []
    for k in range(len(controls)):
        sampled.append(backbone_clearance(robot, scene, backbones[k], float(times[k])))
        if k + 1 == len(controls):
            break
        X = backbones[k].X
        for j in range(1, per_interval):
            share = j / per_interval
            y = controls[k] + share * (controls[k + 1] - controls[k])
            backbone = model.solve(np.concatenate([np.maximum(y[:robot.n_tubes], 0.0),
                                                   y[robot.n_tubes:]]), X0=X)
            X = backbone.X
            t = float(times[k] + share * (times[k + 1] - times[k]))
            sampled.append(backbone_clearance(robot, scene, backbone, t))
    lowest = min(sampled, key=lambda c: c.value)
    return lowest, [c for c in sampled if c.value < threshold]
