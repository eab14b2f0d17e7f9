"""Write the shipped anatomy-like mesh ``config/meshes/bent_vessel.obj``: a solid tube (a vessel)
of circular cross-section swept along a straight piece and a circular bend, closed by flat caps.

    python scripts/make_vessel_mesh.py [OUT.obj]

Units: millimetres in the file (the example scenes scale it by 1e-3). The mesh is closed and
consistently oriented (outward normals), so the planner treats it as a solid.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

RADIUS = 4.0          # mm, the vessel's radius
STRAIGHT = 20.0       # mm of straight tube along +x before the bend
BEND_RADIUS = 20.0    # mm, radius of the bend's centreline (turns from +x towards +y)
BEND_ANGLE = np.pi / 2
AROUND, STRAIGHT_RINGS, BEND_RINGS = 24, 6, 16


def centreline():
    """Stations (points, tangents, normals) along the vessel's axis in the x-y plane."""
    points, tangents = [], []
    for x in np.linspace(-STRAIGHT, 0.0, STRAIGHT_RINGS, endpoint=False):
        points.append([x, 0.0, 0.0])
        tangents.append([1.0, 0.0, 0.0])
    for phi in np.linspace(0.0, BEND_ANGLE, BEND_RINGS):
        points.append([BEND_RADIUS * np.sin(phi), BEND_RADIUS * (1 - np.cos(phi)), 0.0])
        tangents.append([np.cos(phi), np.sin(phi), 0.0])
    return np.array(points), np.array(tangents)


def vessel():
    points, tangents = centreline()
    binormal = np.array([0.0, 0.0, 1.0])
    angles = np.linspace(0.0, 2 * np.pi, AROUND, endpoint=False)
    rings = []
    for point, tangent in zip(points, tangents):
        normal = np.cross(binormal, tangent)
        rings.append(point + RADIUS * (np.cos(angles)[:, None] * normal
                                       + np.sin(angles)[:, None] * binormal))
    vertices = np.vstack(rings + [points[:1], points[-1:]])
    first, last = len(vertices) - 2, len(vertices) - 1
    faces = []
    for r in range(len(rings) - 1):
        for i in range(AROUND):
            a, b = r * AROUND + i, r * AROUND + (i + 1) % AROUND
            c, d = a + AROUND, b + AROUND
            faces += [[a, b, c], [b, d, c]]
    end = (len(rings) - 1) * AROUND
    for i in range(AROUND):
        j = (i + 1) % AROUND
        faces += [[first, j, i], [last, end + i, end + j]]
    return vertices, np.array(faces)


def main(argv) -> int:
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parents[1] / "config" / "meshes" / "bent_vessel.obj"
    vertices, faces = vessel()
    lines = ["# bent_vessel: solid tube, radius %.1f mm, %.0f mm straight + %.0f deg bend of radius "
             "%.0f mm (scripts/make_vessel_mesh.py); units mm" % (RADIUS, STRAIGHT,
                                                                  np.degrees(BEND_ANGLE), BEND_RADIUS)]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    out.write_text("\n".join(lines) + "\n")
    print(f"{out}: {len(vertices)} vertices, {len(faces)} triangles")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
