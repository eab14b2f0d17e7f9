"""Small rotation helpers shared by the layers above (messages, plots). Pure numpy, no ROS.

Quaternions are (x, y, z, w), w scalar: ROS's order and the paper's (q1, q2, q3, q4).
"""

from __future__ import annotations

import numpy as np


def rotation_z_axis(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Third column of the rotation matrix of the unit quaternion (x, y, z, w) (unchecked)."""
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
