"""Example problems as YAML files (``config/examples/``), converted to SI :class:`PlanProblem`.

This is the only place where lengths are converted: every length in an example file (controls L,
positions, tolerance) is given in the file's ``length_unit`` [m], and the objective is evaluated in
that unit too (``PlanProblem.length_unit``), so the file's weights and the reported objective
values keep the paper's meaning (paper-notes, note 10: section 6 uses 0.1 m).

Keys (all optional unless marked)::

    robot: ../robots/table1.yaml        # required, relative to the example file
    length_unit: 0.1                    # [m], default 1
    controls_order: theta_L             # or L_theta (default); section 6 lists [theta, L] (note 9)
    intervals: 10                       # m
    initial_controls: [...]             # required
    reference_controls: [...]           # y_FTL of (13)
    target_controls: [...]              # a configuration whose tip pose the target may name:
    target_position: [x, y, z] | initial_tip | target_controls_tip
    orientation: none | tangent | full  # M1 as (10) or (11)
    target_tangent: [...] | initial_tangent | target_controls_tangent
    target_quaternion: [q1, q2, q3, q4] | target_controls_orientation
    path: {from: initial_tip | [..], to: target | [..]} | target | [[..], ...]   # r_path of (12)
    path_tangent: initial_tangent | [..] | [[..], ...]                          # n_path of (12)
    volume_measure: ftl_deviation | swept_area
    weights: {lambda0: .., lambda1: .., lambda2: .., lambda3: .., lambda: ..}
    cone: {axis: [..] | initial_tangent, half_angle_deg: ..}                    # (16)
    position_tolerance: 0.01            # for UNREACHABLE, in length_unit
    stability_guard: true               # the elastic-stability guard of issue 16 (default on)
    stability_margin: 0.05              # its delta (dimensionless, default 0.05)
    terminal_mode: penalty | constraint # M1 as the paper's penalty (default) or reach mode
    scene: [{type: sphere, center: [..], radius: ..}, ...]   # obstacles (model/scene.py)
    clearance: 0.01                     # from the robot's surface to every obstacle, in length_unit
    time_limit: 30                      # [s] of the demo's request (planner_node's default: 3 s)
    paper_table: {caption: .., columns: [lambda2, J2, J], rows: [[..], ...]}    # values to compare
    variants: {lambda2: [0, 50, 100, 200]}   # the weights the paper reports (paper-tables verb)

``initial_tip`` / ``initial_tangent`` and the ``target_controls_*`` names are the tip pose of the
initial controls and of ``target_controls`` by the loading model's forward kinematics (so that the
planner's own discretisation reaches such a target exactly; the quaternion normalised).
``--set key=value`` overrides (:func:`apply_overrides`) take YAML values; the weight names
lambda0..lambda3 and lambda address ``weights``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ctcr_planner.config import examples_dir
from ctcr_planner.model import KinematicsError, KinematicsModel, Robot, load_robot, shared_model
from ctcr_planner.model.scene import scene_from_config

from .problem import (DEFAULT_CLEARANCE, DEFAULT_STABILITY_MARGIN, InvalidProblem,
                      OrientationMode, PlanProblem, TerminalMode, VolumeMeasure, Weights)

EXAMPLES_DIR = examples_dir()   # the shipped examples (installed share/ctcr_planner/config/examples)
WEIGHT_KEYS = {"lambda0": "lambda0", "lambda1": "lambda1", "lambda2": "lambda2",
               "lambda3": "lambda3", "lambda": "orientation"}


@dataclass
class Example:
    """A loaded example: robot, number of intervals, the SI problem and the paper's values."""

    name: str
    robot: Robot
    intervals: int
    problem: PlanProblem
    data: dict   # the file's content after overrides (lengths still in length_unit)


def apply_overrides(data: dict, overrides) -> dict:
    """Copy of ``data`` with ``key=value`` strings applied (values parsed as YAML)."""
    data = {**data, "weights": dict(data.get("weights", {}))}
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise InvalidProblem(f"--set expects key=value, got {item!r}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise InvalidProblem(f"--set {key.strip()}: not a YAML value ({_one_line(exc)})") from exc
        if key.strip() in WEIGHT_KEYS:
            data["weights"][key.strip()] = value
        else:
            data[key.strip()] = value
    return data


def find_example(name) -> Path:
    """An example file: an existing path, else the name of a shipped example (with or without
    ``.yaml``); raises FileNotFoundError naming the shipped ones."""
    path = Path(name).expanduser()
    if path.is_file():
        return path
    for candidate in (EXAMPLES_DIR / str(name), EXAMPLES_DIR / f"{name}.yaml"):
        if candidate.is_file():
            return candidate
    shipped = sorted(p.stem for p in EXAMPLES_DIR.glob("*.yaml"))
    raise FileNotFoundError(f"no such file, nor a shipped example (one of {shipped} in {EXAMPLES_DIR})")


def load_example(path, overrides=(), model: KinematicsModel | None = None) -> Example:
    """Read an example file and build its SI :class:`PlanProblem`.

    ``initial_tip`` / ``initial_tangent`` are resolved with the forward kinematics of the initial
    controls (``model``, default: the planner's default discretisation of the file's robot, built
    once per robot; pass ``Planner.model`` where a planner exists). A file that is not YAML or
    initial controls without an equilibrium raise :class:`InvalidProblem`.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise InvalidProblem(f"{path.name}: not valid YAML ({_one_line(exc)})") from exc
    if not isinstance(data, dict):
        raise InvalidProblem(f"{path.name}: expected a YAML mapping of keys, got {type(data).__name__}")
    data = apply_overrides(data, overrides)
    try:
        robot = load_robot((path.parent / data["robot"]).resolve())
    except yaml.YAMLError as exc:
        raise InvalidProblem(f"{path.name}: robot {data['robot']}: not valid YAML ({_one_line(exc)})") from exc
    unit = float(data.get("length_unit", 1.0))
    n = robot.n_tubes
    if model is None:
        model = _default_model(robot)
    start = _pose(model, data, "initial_controls", n, unit)
    initial = start.y
    references = {"initial_tip": start.tip_position, "initial_tangent": start.tip_tangent}
    if data.get("target_controls") is not None:
        goal = _pose(model, data, "target_controls", n, unit)
        references.update(target_controls_tip=goal.tip_position,
                          target_controls_tangent=goal.tip_tangent,
                          target_controls_orientation=goal.tip_quaternion
                          / np.linalg.norm(goal.tip_quaternion))
    target = _point(data.get("target_position", "initial_tip"), unit, references)
    references["target"] = target
    orientation = OrientationMode[str(data.get("orientation", "none")).upper()]
    cone = data.get("cone") or {}
    weights = data.get("weights", {})
    unknown = set(weights) - set(WEIGHT_KEYS)
    if unknown:
        raise InvalidProblem(f"{path.name}: unknown weights {sorted(unknown)}; use {sorted(WEIGHT_KEYS)}")
    try:
        scene = scene_from_config(data.get("scene"), unit, path.parent)
    except ValueError as exc:
        raise InvalidProblem(f"{path.name}: {exc}") from exc
    problem = PlanProblem(
        initial_controls=initial,
        target_position=target,
        weights=Weights(**{WEIGHT_KEYS[k]: float(v) for k, v in weights.items()}),
        orientation_mode=orientation,
        target_tangent=_direction(data.get("target_tangent"), references),
        target_quaternion=_reference_or_array(data.get("target_quaternion"), references),
        path_positions=_path(data.get("path"), unit, references),
        path_tangents=_directions(data.get("path_tangent"), references),
        volume_measure=VolumeMeasure[str(data.get("volume_measure", "ftl_deviation")).upper()],
        reference_controls=(_controls(data, "reference_controls", n, unit)
                            if data.get("reference_controls") is not None else None),
        cone_axis=_direction(cone.get("axis"), references),
        cone_half_angle=float(np.radians(cone.get("half_angle_deg", 0.0))),
        length_unit=unit,
        position_tolerance=float(data.get("position_tolerance", 1e-3 / unit)) * unit,
        stability_guard=bool(data.get("stability_guard", True)),
        stability_margin=float(data.get("stability_margin", DEFAULT_STABILITY_MARGIN)),
        terminal_mode=TerminalMode[str(data.get("terminal_mode", "penalty")).upper()],
        obstacles=scene,
        clearance=float(data.get("clearance", DEFAULT_CLEARANCE / unit)) * unit,
        request_id=path.stem)
    return Example(path.stem, robot, int(data.get("intervals", 10)), problem, data)


def _default_model(robot: Robot) -> KinematicsModel:
    """The planner's default discretisation of ``robot`` (for initial_tip), from the process-wide
    cache :func:`~ctcr_planner.model.shared_model`: the model of a Planner sharing its builds."""
    from .planner import PlannerOptions
    options = PlannerOptions()
    return shared_model(robot, intervals_per_segment=options.intervals_per_segment,
                        substeps=options.substeps)


def _pose(model: KinematicsModel, data: dict, key: str, n: int, unit: float):
    """The equilibrium (forward kinematics) of the controls ``data[key]``; InvalidProblem if none."""
    try:
        return model.solve(_controls(data, key, n, unit))
    except KinematicsError as exc:
        raise InvalidProblem(f"{key}: {exc}") from exc


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _controls(data: dict, key: str, n: int, unit: float) -> np.ndarray:
    values = np.asarray(data[key], float).ravel()
    if values.size != 2 * n:
        raise InvalidProblem(f"{key}: expected 2N = {2 * n} numbers, got {values.size}")
    order = str(data.get("controls_order", "L_theta"))
    if order == "theta_L":
        values = np.concatenate([values[n:], values[:n]])
    elif order != "L_theta":
        raise InvalidProblem(f"controls_order must be L_theta or theta_L, got {order!r}")
    return np.concatenate([values[:n] * unit, values[n:]])


def _optional_array(value):
    return None if value is None else np.asarray(value, float)


def _reference_or_array(value, references: dict):
    return np.asarray(references[value], float) if isinstance(value, str) else _optional_array(value)


def _point(value, unit: float, references: dict) -> np.ndarray:
    if isinstance(value, str):
        return np.asarray(references[value], float)
    return np.asarray(value, float) * unit


def _direction(value, references: dict):
    if isinstance(value, str):
        return np.asarray(references[value], float) / np.linalg.norm(references[value])
    return _optional_array(value)


def _path(value, unit: float, references: dict):
    """r_path of (12): a point, a {from, to} straight line or a list of points (evenly in t)."""
    if value is None:
        return None
    if isinstance(value, dict):
        return np.vstack([_point(value["from"], unit, references), _point(value["to"], unit, references)])
    if isinstance(value, str):
        return _point(value, unit, references)[None, :]
    return np.atleast_2d(np.asarray(value, float)) * unit


def _directions(value, references: dict):
    if value is None:
        return None
    if isinstance(value, str):
        return _direction(value, references)[None, :]
    return np.atleast_2d(np.asarray(value, float))
