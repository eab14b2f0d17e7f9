"""The ``obstacles`` topic (issue 21): ObstacleSet messages <-> the model's Scene, their validation,
obstacle markers, and :class:`ObstacleInput`, the latest scene a node keeps.

An ObstacleSet (msg/ObstacleSet.msg) holds shape_msgs/SolidPrimitive BOX, SPHERE, CYLINDER and
ObstacleSet.CAPSULE with poses, and shape_msgs/Mesh with poses, in the planner's base frame. A set
that cannot be taken (another frame, pose lists of the wrong length, NaN or non-unit poses,
degenerate or unknown primitives, empty meshes) is kept as invalid: every request planned while it
is the latest is INVALID_REQUEST with the reason. Markers (namespace ``obstacles``, translucent
orange): SPHERE, CUBE, CYLINDER, a capsule as a CYLINDER and two SPHEREs, a mesh as a
TRIANGLE_LIST, first a DELETEALL.
"""

from __future__ import annotations

import threading

import numpy as np
from scipy.spatial.transform import Rotation
from geometry_msgs.msg import Point, Pose
from shape_msgs.msg import Mesh, MeshTriangle, SolidPrimitive
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ctcr_planner.model.mesh import TriangleMesh
from ctcr_planner.model.primitives import Box, Capsule, Cylinder, Sphere, rotation_matrix
from ctcr_planner.model.scene import Scene
from ctcr_planner.msg import ObstacleSet
from ctcr_planner.ocp import InvalidProblem

from .topics import QOS

COLOR = ColorRGBA(r=1.0, g=0.55, b=0.1, a=0.5)
DIMENSIONS = {SolidPrimitive.SPHERE: 1, SolidPrimitive.BOX: 3, SolidPrimitive.CYLINDER: 2,
              ObstacleSet.CAPSULE: 2}


def _pose(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    p, q = pose.position, pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])


def primitive(shape: SolidPrimitive, pose: Pose):
    """The model primitive of a SolidPrimitive at ``pose`` (ValueError with the reason)."""
    if shape.type not in DIMENSIONS:
        raise ValueError(f"unknown shape type {shape.type} (BOX {SolidPrimitive.BOX}, SPHERE "
                         f"{SolidPrimitive.SPHERE}, CYLINDER {SolidPrimitive.CYLINDER}, CAPSULE "
                         f"{ObstacleSet.CAPSULE})")
    dims = np.asarray(shape.dimensions, float)
    if dims.size != DIMENSIONS[shape.type]:
        raise ValueError(f"type {shape.type} needs {DIMENSIONS[shape.type]} dimensions, got {dims.size}")
    center, orientation = _pose(pose)
    if shape.type == SolidPrimitive.SPHERE:
        return Sphere(center, dims[0])
    if shape.type == SolidPrimitive.BOX:
        return Box(center, dims, orientation)
    height, radius = dims
    if shape.type == SolidPrimitive.CYLINDER:
        return Cylinder(center, radius, height, orientation)
    if not (np.isfinite(height) and height >= 0):
        raise ValueError(f"capsule height must be finite and >= 0, got {height}")
    axis = rotation_matrix("capsule orientation", orientation)[:, 2]
    return Capsule(center - axis * height / 2, center + axis * height / 2, radius)


def mesh(shape: Mesh, pose: Pose) -> TriangleMesh:
    center, orientation = _pose(pose)
    vertices = np.array([[v.x, v.y, v.z] for v in shape.vertices], float).reshape(-1, 3)
    triangles = np.array([list(t.vertex_indices) for t in shape.triangles], np.int64).reshape(-1, 3)
    return TriangleMesh(vertices, triangles, center, orientation)


def scene_from_message(msg: ObstacleSet, frame_id: str) -> Scene:
    """The Scene of an ObstacleSet in the planner's frame; InvalidProblem with the reason."""
    if msg.header.frame_id not in ("", frame_id):
        raise InvalidProblem(f"obstacles: frame {msg.header.frame_id!r} is not the planner's "
                             f"frame {frame_id!r}")
    for shapes, poses, name in ((msg.primitives, msg.primitive_poses, "primitive"),
                                (msg.meshes, msg.mesh_poses, "mesh")):
        if len(shapes) != len(poses):
            raise InvalidProblem(f"obstacles: {len(shapes)} {name}s but {len(poses)} {name}_poses")
    obstacles = []
    for kind, make, shapes, poses in (("primitive", primitive, msg.primitives, msg.primitive_poses),
                                      ("mesh", mesh, msg.meshes, msg.mesh_poses)):
        for i, (shape, pose) in enumerate(zip(shapes, poses)):
            try:
                obstacles.append(make(shape, pose))
            except ValueError as exc:
                raise InvalidProblem(f"obstacles: {kind} {i}: {exc}") from exc
    return Scene(obstacles)


def _pose_message(center, orientation=(0.0, 0.0, 0.0, 1.0)) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(c) for c in center)
    q = pose.orientation
    q.x, q.y, q.z, q.w = (float(c) for c in orientation)
    return pose


def _capsule_pose(capsule: Capsule) -> Pose:
    """The pose of a capsule (centre, its z axis along the segment)."""
    axis = capsule.end - capsule.start
    length = float(np.linalg.norm(axis))
    rotation = (Rotation.align_vectors([axis / length], [[0.0, 0.0, 1.0]])[0] if length > 0
                else Rotation.identity())
    return _pose_message((capsule.start + capsule.end) / 2, rotation.as_quat())


def obstacle_message(scene: Scene, header: Header) -> ObstacleSet:
    """The ObstacleSet of a Scene (the inverse of :func:`scene_from_message`)."""
    msg = ObstacleSet(header=header)
    for o in scene.obstacles:
        if isinstance(o, TriangleMesh):
            msg.meshes.append(Mesh(
                triangles=[MeshTriangle(vertex_indices=[int(i) for i in t]) for t in o.triangles],
                vertices=[Point(x=float(x), y=float(y), z=float(z)) for x, y, z in o.vertices]))
            msg.mesh_poses.append(_pose_message(o.center, o.orientation))
            continue
        if isinstance(o, Sphere):
            shape, pose = SolidPrimitive(type=SolidPrimitive.SPHERE, dimensions=[o.radius]), \
                _pose_message(o.center)
        elif isinstance(o, Box):
            shape = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[float(v) for v in o.size])
            pose = _pose_message(o.center, o.orientation)
        elif isinstance(o, Cylinder):
            shape = SolidPrimitive(type=SolidPrimitive.CYLINDER, dimensions=[o.height, o.radius])
            pose = _pose_message(o.center, o.orientation)
        else:
            shape = SolidPrimitive(type=ObstacleSet.CAPSULE, dimensions=[
                float(np.linalg.norm(o.end - o.start)), o.radius])
            pose = _capsule_pose(o)
        msg.primitives.append(shape)
        msg.primitive_poses.append(pose)
    return msg


def obstacle_markers(msg: ObstacleSet, scene: Scene) -> MarkerArray:
    """Markers of a valid ObstacleSet (module docstring), in its header."""
    markers = [Marker(header=msg.header, ns="obstacles", action=Marker.DELETEALL)]

    def add(kind, pose, scale, **extra):
        marker = Marker(header=msg.header, ns="obstacles", id=len(markers), type=kind,
                        action=Marker.ADD, pose=pose, color=COLOR, **extra)
        marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in scale)
        markers.append(marker)

    for shape, pose in zip(msg.primitives, msg.primitive_poses):
        d = list(shape.dimensions)
        if shape.type == SolidPrimitive.SPHERE:
            add(Marker.SPHERE, pose, [2 * d[0]] * 3)
        elif shape.type == SolidPrimitive.BOX:
            add(Marker.CUBE, pose, d)
        else:
            add(Marker.CYLINDER, pose, [2 * d[1], 2 * d[1], d[0]])
    for o in scene.obstacles:
        if isinstance(o, Capsule):
            for end in (o.start, o.end):
                add(Marker.SPHERE, _pose_message(end), [2 * o.radius] * 3)
    for shape, pose in zip(msg.meshes, msg.mesh_poses):
        points = [shape.vertices[i] for t in shape.triangles for i in t.vertex_indices]
        add(Marker.TRIANGLE_LIST, pose, [1.0, 1.0, 1.0], points=points)
    return MarkerArray(markers=markers)


class ObstacleInput:
    """The latest ``obstacles`` set of a node (subscribed latched), validated in the frame
    ``frame_id()``; if ``markers``, the markers of each valid set go out latched on
    ``obstacle_markers`` (the publisher appears with the first one: a graph without obstacles,
    and its bags, have no such topic). ``current()`` is the Scene (empty before any set), or
    raises InvalidProblem while the latest set is invalid. Thread-safe (the planner's worker
    reads it)."""

    def __init__(self, node, frame_id, markers: bool = False):
        self._node, self._frame_id = node, frame_id
        self._lock = threading.Lock()
        self._scene, self._error = Scene(), None
        self._markers, self._publish_markers = None, markers
        self._subscription = node.create_subscription(ObstacleSet, "obstacles", self._on_obstacles,
                                                      QOS["obstacles"])

    def _on_obstacles(self, msg: ObstacleSet) -> None:
        try:
            scene, error = scene_from_message(msg, self._frame_id()), None
        except InvalidProblem as exc:
            scene, error = Scene(), str(exc)
            self._node.get_logger().warning(f"invalid obstacle set: {error}")
        with self._lock:
            self._scene, self._error = scene, error
        if error is None:
            self._node.get_logger().info(f"obstacle set of {len(scene)} obstacle(s)")
            if self._publish_markers:
                if self._markers is None:
                    self._markers = self._node.create_publisher(MarkerArray, "obstacle_markers",
                                                                QOS["obstacle_markers"])
                self._markers.publish(obstacle_markers(msg, scene))

    def destroy(self) -> None:
        """Remove the subscription and the marker publisher (a managed node's cleanup)."""
        self._node.destroy_subscription(self._subscription)
        if self._markers is not None:
            self._node.destroy_publisher(self._markers)
            self._markers = None

    def current(self) -> Scene:
        with self._lock:
            if self._error is not None:
                raise InvalidProblem(self._error)
            return self._scene
