"""ctcr_planner.model.geometry: the z axis of a quaternion's rotation, against rotation matrices
built from an axis and an angle (Rodrigues), not from the quaternion formula."""

from __future__ import annotations

import numpy as np
import pytest

from ctcr_planner.model.geometry import rotation_z_axis


def rodrigues(axis, angle) -> np.ndarray:
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.mark.parametrize("axis, angle", [((1, 0, 0), 0.0), ((1, 0, 0), np.pi / 2),
                                         ((0, 1, 0), np.pi / 2), ((0, 0, 1), 1.0),
                                         ((1, -2, 0.5), 2.5), ((0.3, 0.4, -1), -0.7)])
def test_the_z_axis_is_the_third_column_of_the_rotation(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    x, y, z = np.sin(angle / 2) * k
    w = np.cos(angle / 2)
    np.testing.assert_allclose(rotation_z_axis(x, y, z, w), rodrigues(axis, angle)[:, 2],
                               atol=1e-12)
    np.testing.assert_allclose(rotation_z_axis(-x, -y, -z, -w), rodrigues(axis, angle)[:, 2],
                               atol=1e-12)   # q and -q: one rotation


def test_the_message_layer_uses_the_model_helper():
    from ctcr_planner.nodes import plan_messages

    assert plan_messages.rotation_z_axis is rotation_z_axis
