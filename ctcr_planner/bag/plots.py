"""Figures from a bag, after the paper's: the backbone evolution (Fig. 2a), the controls y(t)
(Fig. 2b) and the tip tangent angle to its target over pseudo-time (Fig. 3b); and the elastic
stability margin along the plan (issue 16). matplotlib, Agg.

The plan shown is the last ``plan_result`` with a plan (SUCCEEDED or UNREACHABLE: not a
TIME_LIMIT iterate, whose controls would sit next to an earlier plan's markers); its
``plan_request`` (same request_id) gives the tangent target. The backbone figure uses the
``planned_backbone`` markers (doc/ARCHITECTURE.md conventions) and draws the last
``obstacle_markers`` (issue 21) as translucent surfaces; the tangent angle needs the tip tangent
at every time node, computed with the model's forward kinematics from the planned controls. The
margin figure
follows the planned controls by continuation from the equilibrium at y(0) (as sim_node does:
model/continuation.py) and adds the margins the simulator reported in ``execution_status`` while
executing the plan's ``planned_trajectory``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .reader import Bag, BagError

PLAN_RESULT, PLAN_REQUEST = "/plan_result", "/plan_request"
PLANNED_BACKBONE, TARGET_POSE = "/planned_backbone", "/target_pose"
PLANNED_TRAJECTORY, EXECUTION_STATUS = "/planned_trajectory", "/execution_status"
OBSTACLE_MARKERS = "/obstacle_markers"
DPI = 200


@dataclass
class PlanData:
    """The messages of one plan found in a bag (any of them may be missing)."""

    result: object = None        # ctcr_planner/PlanResult
    request: object = None       # ctcr_planner/PlanRequest
    backbone: object = None      # visualization_msgs/MarkerArray
    target_pose: object = None   # geometry_msgs/PoseStamped
    obstacles: object = None     # visualization_msgs/MarkerArray (the planner's obstacle markers)
    executed: list = field(default_factory=list)   # ctcr_planner/ExecutionStatus of the last trajectory


@dataclass
class MarginsAlongPlan:
    """Stability margins of a plan followed by continuation: at the nodes (t (m+1,), nodes),
    at the continuation steps (step_t, steps), and the t of any snap."""

    t: np.ndarray
    nodes: np.ndarray
    step_t: np.ndarray
    steps: np.ndarray
    snap_t: np.ndarray


def load_plan(bag: Bag) -> PlanData:
    """The last plan of the bag (a result with a plan) with its request, backbone markers and
    target pose."""
    from ctcr_planner.ocp import PlanStatus

    with_plan = {int(status) for status in PlanStatus if status.has_plan}
    data = PlanData()
    requests, trajectory, statuses = {}, None, []
    topics = [t for t in (PLAN_RESULT, PLAN_REQUEST, PLANNED_BACKBONE, TARGET_POSE,
                          PLANNED_TRAJECTORY, EXECUTION_STATUS, OBSTACLE_MARKERS) if t in bag.topics]
    for raw, msg in bag.decoded(topics):
        if raw.topic == PLAN_RESULT:
            if msg.status in with_plan and len(msg.points) > 0:
                data.result = msg
        elif raw.topic == PLAN_REQUEST:
            requests[msg.request_id] = msg
            data.request = msg
        elif raw.topic == PLANNED_BACKBONE:
            data.backbone = msg
        elif raw.topic == TARGET_POSE:
            data.target_pose = msg
        elif raw.topic == OBSTACLE_MARKERS:
            data.obstacles = msg
        elif raw.topic == PLANNED_TRAJECTORY:
            trajectory = msg
        else:
            statuses.append(msg)
    if data.result is not None and data.result.request_id in requests:
        data.request = requests[data.result.request_id]
    if trajectory is not None:
        data.executed = [s for s in statuses if s.trajectory_stamp == trajectory.header.stamp]
    return data


def controls(result) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (m+1,), L (m+1, N) [m], theta (m+1, N) [rad]) of a PlanResult."""
    n = result.n_tubes
    for k, p in enumerate(result.points):
        if len(p.segment_lengths) != n or len(p.rotations) != n:
            raise BagError(f"{PLAN_RESULT}: control point {k} has {len(p.segment_lengths)} "
                           f"segment lengths and {len(p.rotations)} rotations, n_tubes is {n}")
    t = np.array([p.t for p in result.points])
    lengths = np.array([list(p.segment_lengths) for p in result.points])
    rotations = np.array([list(p.rotations) for p in result.points])
    return t, lengths, rotations


def tangent_target(data: PlanData) -> np.ndarray | None:
    """The unit target tangent n_tar of the plan, or None when there is no tangent target."""
    from ctcr_planner.model.geometry import rotation_z_axis
    from ctcr_planner.ocp import OrientationMode

    request = data.request
    if request is not None and request.orientation_mode == OrientationMode.TANGENT:
        n = request.target_tangent
        vector = np.array([n.x, n.y, n.z])
    elif request is not None and request.orientation_mode == OrientationMode.FULL:
        q = request.target_orientation
        vector = rotation_z_axis(q.x, q.y, q.z, q.w)
    elif request is None and data.target_pose is not None:
        q = data.target_pose.pose.orientation
        if q.x == q.y == q.z == q.w == 0.0:
            return None
        vector = rotation_z_axis(q.x, q.y, q.z, q.w)
    else:
        return None
    norm = np.linalg.norm(vector)
    return vector / norm if norm > 0 else None


def _plan_model(result, robot_file):
    """The model of ``robot_file`` (checked against the plan's tube count)."""
    from ctcr_planner.model import load_robot, shared_model

    robot = load_robot(robot_file)
    if robot.n_tubes != result.n_tubes:
        raise BagError(f"robot {robot_file} has {robot.n_tubes} tubes, the plan {result.n_tubes}")
    return shared_model(robot)


def tip_tangent_angles(result, robot_file, target: np.ndarray) -> np.ndarray:
    """Angle [rad] between the tip tangent d3(y(t_k)) and ``target`` at every time node."""
    from ctcr_planner.model import KinematicsError

    model = _plan_model(result, robot_file)
    _, lengths, rotations = controls(result)
    angles = []
    for L, theta in zip(lengths, rotations):
        try:
            d3 = model.solve(np.concatenate([L, theta])).tip_tangent
        except KinematicsError as exc:
            raise BagError(f"forward kinematics of the plan failed: {exc}") from None
        angles.append(np.arccos(np.clip(np.dot(d3, target) / np.linalg.norm(d3), -1.0, 1.0)))
    return np.array(angles)


def plan_margins(result, robot_file) -> MarginsAlongPlan:
    """The stability margins along a PlanResult: its controls followed by continuation
    (model.continuation.follow, steps of at most 0.02 rad and 1 mm) from the stable equilibrium
    at y(0) that the forward kinematics finds, as the simulator starts."""
    from ctcr_planner.model import KinematicsError
    from ctcr_planner.model.continuation import follow

    model = _plan_model(result, robot_file)
    t, lengths, rotations = controls(result)
    Y = np.hstack([lengths, rotations])
    step_t, steps, snap_t = [], [], []
    try:
        backbone = model.solve(Y[0])
        nodes = [backbone.stability_margin]
        for k in range(len(Y) - 1):
            followed = follow(model, backbone, Y[k + 1])
            step_t += [t[k] + f * (t[k + 1] - t[k]) for f in followed.fractions]
            steps += followed.margins
            snap_t += [t[k] + s.fraction * (t[k + 1] - t[k]) for s in followed.snaps]
            backbone = followed.backbone
            nodes.append(backbone.stability_margin)
    except KinematicsError as exc:
        raise BagError(f"forward kinematics of the plan failed: {exc}") from None
    return MarginsAlongPlan(t, np.array(nodes), np.array(step_t), np.array(steps), np.array(snap_t))


def _figure(**kwargs):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt, plt.figure(**kwargs)


def _rgba(colour) -> tuple:
    return (colour.r, colour.g, colour.b, colour.a)


def _xyz_mm(points) -> np.ndarray:
    return 1e3 * np.array([[p.x, p.y, p.z] for p in points]).reshape(-1, 3)


def plot_backbone(markers, n_tubes: int | None, path: Path, obstacles=None) -> Path:
    """Fig. 2a: backbones at the time nodes (sections coloured by tube count) and the tip trace;
    left the whole robot, right a close-up of the tip region (:func:`tip_region`), where small
    motions such as 6.3's reorientation are visible; the ``obstacles`` markers as surfaces."""
    from matplotlib.lines import Line2D

    plt, fig = _figure(figsize=(11, 5.5))
    whole, close_up = (fig.add_subplot(1, 2, i, projection="3d") for i in (1, 2))
    legend, everything, tip_points = {}, [np.zeros((1, 3))], []
    for m in (obstacles.markers if obstacles is not None else []):
        surface = obstacle_surface(m)
        if surface is None:
            continue
        vertices, faces = surface
        legend.setdefault("obstacle", OBSTACLE_COLOUR)
        for ax in (whole, close_up):
            ax.plot_trisurf(*vertices.T, triangles=faces, color=OBSTACLE_COLOUR, alpha=0.35,
                            linewidth=0, axlim_clip=True)
        everything.append(vertices)
    for m in markers.markers:
        drawing = _marker_drawing(m, n_tubes, legend)
        if drawing is None:
            continue
        draw, xyz, style = drawing
        getattr(whole, draw)(*xyz.T, **style)
        close_up_xyz = resampled_polyline(xyz) if draw == "plot" else xyz
        getattr(close_up, draw)(*close_up_xyz.T, axlim_clip=True, **style)
        everything.append(xyz)
        if m.ns in ("tip_trace", "target"):
            tip_points.append(xyz)
    _set_axes(whole, *_equal_box(np.vstack(everything)), "Backbone evolution")
    if tip_points:
        _set_axes(close_up, *tip_region(np.vstack(tip_points)), "Tip region (close-up)")
    else:
        close_up.remove()
    labels = {"tip_trace": "tip trace", "path": "requested path", "target": "target",
              "obstacle": "obstacles"}
    handles = [Line2D([], [], color=c, marker="o" if k == "target" else None,
                      linestyle="none" if k == "target" else "-",
                      label=labels.get(k, f"{k} tube{'s' if k != 1 else ''}"))
               for k, c in sorted(legend.items(), key=_legend_order)]
    whole.legend(handles=handles, loc="upper left", fontsize=8)
    fig.subplots_adjust(left=0.02, right=0.95, bottom=0.04, top=0.93, wspace=0.15)
    return _save(plt, fig, path, tight=False)


def _marker_drawing(m, n_tubes: int | None, legend: dict):
    """(Axes3D method, points [mm], style) of one marker of the backbone figure, or None for
    markers it does not show; adds the marker's legend entry to ``legend``."""
    if m.ns == "backbone" and len(m.points) > 1:
        if n_tubes:
            legend.setdefault(m.id % n_tubes + 1, (m.color.r, m.color.g, m.color.b))
        return "plot", _xyz_mm(m.points), {"color": _rgba(m.color),
                                           "linewidth": 1.6 if m.color.a >= 1 else 0.9}
    if m.ns in ("tip_trace", "path") and len(m.points) > 1:
        legend.setdefault(m.ns, _rgba(m.color)[:3])
        return "plot", _xyz_mm(m.points), {"color": _rgba(m.color)[:3], "linewidth": 1.2,
                                           "linestyle": "-" if m.ns == "tip_trace" else "--"}
    if m.ns == "target":
        legend.setdefault("target", _rgba(m.color)[:3])
        return "scatter", _xyz_mm([m.pose.position]), {"s": 60, "color": _rgba(m.color)[:3],
                                                       "edgecolors": "k", "depthshade": False}
    return None


OBSTACLE_COLOUR = (1.0, 0.55, 0.1)


def obstacle_surface(m):
    """(vertices [mm] (V, 3), triangles (T, 3)) of an obstacle marker (SPHERE, CUBE, CYLINDER,
    TRIANGLE_LIST) in the marker's frame, or None for other markers."""
    from ctcr_planner.model.primitives import rotation_matrix

    if m.ns != "obstacles" or m.type not in (m.SPHERE, m.CUBE, m.CYLINDER, m.TRIANGLE_LIST):
        return None
    scale = np.array([m.scale.x, m.scale.y, m.scale.z])
    if m.type == m.TRIANGLE_LIST:
        local = np.array([[p.x, p.y, p.z] for p in m.points]).reshape(-1, 3)
        faces = np.arange(len(local)).reshape(-1, 3)
    elif m.type == m.CUBE:
        local = (np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
                 * scale / 2)
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    else:   # rings of a surface of revolution about z: latitudes, or cap centre, rims, cap centre
        latitudes = np.linspace(0, np.pi, 13)
        radius, height = ((np.sin(latitudes), -np.cos(latitudes)) if m.type == m.SPHERE else
                          (np.array([0.0, 1.0, 1.0, 0.0]), np.array([-1.0, -1.0, 1.0, 1.0])))
        around = np.linspace(0, 2 * np.pi, 25)[:-1]
        local = np.column_stack([np.outer(radius, np.cos(around)).ravel(),
                                 np.outer(radius, np.sin(around)).ravel(),
                                 np.repeat(height, len(around))]) * scale / 2
        a = np.arange(len(around))
        lower, upper = [r * len(a) for r in range(len(height) - 1)], [r * len(a) for r in range(1, len(height))]
        b = np.roll(a, -1)
        faces = np.vstack([np.column_stack([lo + a, lo + b, up + a]) for lo, up in zip(lower, upper)]
                          + [np.column_stack([lo + b, up + b, up + a]) for lo, up in zip(lower, upper)])
    q = m.pose.orientation
    rotation = rotation_matrix("obstacle marker", [q.x, q.y, q.z, q.w])
    position = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
    return 1e3 * (local @ rotation.T + position), faces


TIP_REGION_MIN_HALF_WIDTH = 10.0   # [mm] of the close-up's cube
CLOSE_UP_SPACING = 0.2             # [mm] between the points of a line in the close-up


def resampled_polyline(xyz: np.ndarray) -> np.ndarray:
    """The polyline resampled every CLOSE_UP_SPACING (the close-up clips at its limits point by
    point, so the few marker points inside it would draw nothing)."""
    arclength = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xyz, axis=0), axis=1))])
    s = np.linspace(0.0, arclength[-1], max(int(arclength[-1] / CLOSE_UP_SPACING), 1) + 1)
    return np.column_stack([np.interp(s, arclength, xyz[:, i]) for i in range(3)])


def tip_region(tip_xyz: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and half width [mm] of the close-up cube: the tip trace and target with a margin of
    half their extent on every side, at least ``TIP_REGION_MIN_HALF_WIDTH``."""
    centre, half = _equal_box(tip_xyz)
    return centre, max(2.0 * half, TIP_REGION_MIN_HALF_WIDTH)


def _legend_order(item) -> tuple:
    """Sections by descending tube count, then tip trace, path, target."""
    key = item[0]
    if isinstance(key, int):
        return (0, -key)
    return (1, ("tip_trace", "path", "target", "obstacle").index(key))


def _equal_box(xyz: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and half width of the smallest cube around the points (half width >= 1 mm)."""
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    return (lo + hi) / 2, max((hi - lo).max() / 2, 1.0)


def _set_axes(ax, centre: np.ndarray, half: float, title: str) -> None:
    from matplotlib.ticker import MaxNLocator

    limits = (ax.set_xlim, ax.set_ylim, ax.set_zlim)
    for axis, setter, c in zip((ax.xaxis, ax.yaxis, ax.zaxis), limits, centre):
        setter(c - half, c + half)
        axis.set_major_locator(MaxNLocator(5))
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title(title)


def plot_controls(result, path: Path) -> Path:
    """Fig. 2b: segment lengths L_k(t) and tube rotations theta_k(t) over pseudo-time."""
    t, lengths, rotations = controls(result)
    plt, fig = _figure(figsize=(6, 5))
    top, bottom = fig.subplots(2, 1, sharex=True)
    for k in range(lengths.shape[1]):
        top.plot(t, 1e3 * lengths[:, k], marker=".", label=f"$L_{k + 1}$")
        bottom.plot(t, np.degrees(rotations[:, k]), marker=".", label=rf"$\theta_{k + 1}$")
    top.set_ylabel("segment length [mm]")
    bottom.set_ylabel("rotation [deg]")
    bottom.set_xlabel("pseudo-time t")
    top.set_title("Controls y(t)")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=lengths.shape[1])
    return _save(plt, fig, path)


def plot_tangent_angle(t: np.ndarray, angles: np.ndarray, path: Path) -> Path:
    """Fig. 3b: angle between the tip tangent and the target tangent over pseudo-time."""
    plt, fig = _figure(figsize=(6, 3.5))
    ax = fig.add_subplot()
    ax.plot(t, np.degrees(angles), marker=".", color="tab:purple")
    ax.set_xlabel("pseudo-time t")
    ax.set_ylabel("tip tangent angle to target [deg]")
    ax.set_title("Tip orientation")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    return _save(plt, fig, path)


def plot_stability_margin(margins: MarginsAlongPlan, executed: list, delta: float,
                          path: Path) -> Path:
    """The stability margin min_s det G over pseudo-time: plan nodes, continuation steps, the
    simulator's reported margins (``executed`` ExecutionStatus, t = progress), any snap, the
    guard's delta and the fold (0)."""
    plt, fig = _figure(figsize=(6, 3.5))
    ax = fig.add_subplot()
    ax.plot(margins.step_t, margins.steps, color="tab:blue", linewidth=0.8,
            label="continuation steps")
    ax.plot(margins.t, margins.nodes, "o", color="tab:blue", markersize=4, label="plan nodes")
    shown = [s for s in executed if np.isfinite(s.stability_margin)]
    if shown:
        ax.plot([s.progress for s in shown], [s.stability_margin for s in shown], ".",
                color="tab:green", markersize=3, label="executed (sim_node)")
    for k, t in enumerate(margins.snap_t):
        ax.axvline(t, color="tab:red", linewidth=1.0, label="snap" if k == 0 else None)
    ax.axhline(delta, color="tab:orange", linestyle="--", linewidth=1.0,
               label=f"guard $\\delta$ = {delta:g}")
    ax.axhline(0.0, color="k", linewidth=0.8)
    lowest = min([0.0, *margins.nodes, *margins.steps])
    ax.set_ylim(lowest - 0.05, 1.05)
    ax.set_xlabel("pseudo-time t")
    ax.set_ylabel(r"stability margin min$_s$ det $G$")
    ax.set_title("Elastic stability (1: uncoupled, 0: fold)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(plt, fig, path)


def _save(plt, fig, path: Path, tight: bool = True) -> Path:
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_bag(bag_path, out_dir, robot_file, recover: bool = False) -> list[Path]:
    """Write every figure the bag has data for into ``out_dir``; returns the PNG paths."""
    bag = Bag(bag_path, recover=recover)
    if bag.message_count == 0:
        raise BagError(f"{bag_path}: the bag holds no messages")
    data = load_plan(bag)
    if data.result is None and data.backbone is None:
        raise BagError(f"{bag_path}: no {PLAN_RESULT} with a plan and no "
                       f"{PLANNED_BACKBONE} to plot")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    if data.backbone is not None:
        n_tubes = data.result.n_tubes if data.result is not None else None
        written.append(plot_backbone(data.backbone, n_tubes, out / "backbone_evolution.png",
                                     data.obstacles))
    if data.result is not None:
        written.append(plot_controls(data.result, out / "controls.png"))
        target = tangent_target(data)
        if target is not None:
            t, _, _ = controls(data.result)
            angles = tip_tangent_angles(data.result, robot_file, target)
            written.append(plot_tangent_angle(t, angles, out / "tip_tangent_angle.png"))
        from ctcr_planner.ocp.problem import DEFAULT_STABILITY_MARGIN   # planner_node's delta
        written.append(plot_stability_margin(plan_margins(data.result, robot_file), data.executed,
                                             DEFAULT_STABILITY_MARGIN, out / "stability_margin.png"))
    return written
