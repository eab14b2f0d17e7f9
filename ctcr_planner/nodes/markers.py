"""RViz markers of backbones, tip trace, target and path (doc/ARCHITECTURE.md, "Markers").

Every MarkerArray starts with a DELETEALL marker. Namespaces: ``backbone`` (one LINE_STRIP per
time node and section, id = k * N + (tubes in section - 1), coloured by the number of tubes in the
section as the paper's Figure 2: 3 black, 2 red, 1 blue, 4+ grey; first and last time node
opaque, the others translucent), ``tip_trace`` (green), ``target`` (yellow sphere), ``path``
(magenta, only with a path).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ctcr_planner.model import Backbone

SECTION_COLOURS = {3: (0.0, 0.0, 0.0), 2: (0.85, 0.1, 0.1), 1: (0.1, 0.2, 0.9)}
OTHER_SECTION_COLOUR = (0.5, 0.5, 0.5)
INTERMEDIATE_ALPHA = 0.35
BACKBONE_WIDTH = 0.002   # m
TRACE_WIDTH = 0.001      # m
TARGET_DIAMETER = 0.006  # m


def _colour(rgb, alpha: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(alpha))


def _points(positions) -> list[Point]:
    return [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in np.asarray(positions)]


def _marker(header: Header, namespace: str, marker_id: int, marker_type: int, colour: ColorRGBA,
            width: float) -> Marker:
    marker = Marker(header=header, ns=namespace, id=marker_id, type=marker_type,
                    action=Marker.ADD, color=colour)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = width
    return marker


def sections(backbone: Backbone, n_tubes: int) -> list[tuple[int, np.ndarray]]:
    """(number of tubes, sample positions) of every non-empty section, from the base to the tip.

    The backbone samples are ordered S_N, ..., S_1 with the same number of samples per segment;
    neighbouring sections share their boundary sample.
    """
    per_segment = (len(backbone.s) - 1) // n_tubes
    result = []
    for j in range(n_tubes):
        if backbone.segment_ends[j + 1] > backbone.segment_ends[j]:
            result.append((n_tubes - j, backbone.r[j * per_segment:(j + 1) * per_segment + 1]))
    return result


def backbone_markers(header: Header, backbones: Sequence[Backbone], n_tubes: int) -> list[Marker]:
    """The ``backbone`` LINE_STRIPs of every time node (first and last opaque)."""
    markers = []
    last = len(backbones) - 1
    for k, backbone in enumerate(backbones):
        alpha = 1.0 if k in (0, last) else INTERMEDIATE_ALPHA
        for tubes, positions in sections(backbone, n_tubes):
            marker = _marker(header, "backbone", k * n_tubes + tubes - 1, Marker.LINE_STRIP,
                             _colour(SECTION_COLOURS.get(tubes, OTHER_SECTION_COLOUR), alpha),
                             BACKBONE_WIDTH)
            marker.points = _points(positions)
            markers.append(marker)
    return markers


def _delete_all(header: Header) -> Marker:
    return Marker(header=header, action=Marker.DELETEALL)


def robot_markers(header: Header, backbone: Backbone, n_tubes: int) -> MarkerArray:
    """The current configuration (sim_node's ``backbone`` topic)."""
    return MarkerArray(markers=[_delete_all(header)] + backbone_markers(header, [backbone], n_tubes))


def plan_markers(header: Header, backbones: Sequence[Backbone], n_tubes: int, target,
                 path: np.ndarray | None = None) -> MarkerArray:
    """A plan (planner_node's ``planned_backbone``): backbones at the time nodes, the tip trace,
    the target r_tar and, if given, the requested path (P x 3)."""
    markers = [_delete_all(header)] + backbone_markers(header, backbones, n_tubes)
    trace = _marker(header, "tip_trace", 0, Marker.LINE_STRIP, _colour((0.1, 0.75, 0.1)), TRACE_WIDTH)
    trace.points = _points([b.tip_position for b in backbones])
    sphere = _marker(header, "target", 0, Marker.SPHERE, _colour((0.95, 0.85, 0.1)), TARGET_DIAMETER)
    sphere.pose.position = _points([target])[0]
    markers += [trace, sphere]
    if path is not None and len(path) > 0:
        line = _marker(header, "path", 0, Marker.LINE_STRIP, _colour((0.85, 0.1, 0.85)), TRACE_WIDTH)
        line.points = _points(path)
        markers.append(line)
    return MarkerArray(markers=markers)
