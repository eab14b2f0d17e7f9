"""Planning among obstacles (issue 21): the planner's steps for a request with a scene. No ROS.

Each IPOPT solve of such a request (:func:`run`):

1. Selection: the obstacles whose bounding sphere comes within SELECTION_MARGIN (plus the
   clearance and the outer tube radius) of the guessed motion (the start point's backbones at
   every node, the target, the path) become the NLP's obstacles (``clearance.py``): primitives in
   the smallest slot tier that holds them (the nearest ones if there are more), meshes as fields.
2. The solve, the clearance rows of t_1..t_m bound at surface radius + clearance (+ the extra of
   step 3).
3. The verifier's post-solve check (``collision.py``) samples the motion; where the clearance is
   below its threshold (min(clearance, the start's clearance) / 2) the plan is COLLISION. Then, at
   most CLEARANCE_RETRIES times within the time limit, the NLP is refined and solved again
   the obstacles near the plan join the selection, and the
   rows of the points within REFINE_WINDOW samples of each violation, at the nodes around it, are
   raised by INFLATION times (clearance - the clearance found), and the solve restarts from the
   plan (a primal start: a warm start's small barrier parameter suits the raised bounds badly).
   Between points and between nodes the rows cannot see the obstacles; this closes those gaps.
4. Otherwise the result stays COLLISION, with the smallest clearance reached.

The time limit covers the solves, not the builds: the time taken to select the obstacles (a new
mesh shape's B-spline) and to build an NLP of a new slot tier or mesh is added to the deadline.

A start whose clearance is <= 0 (in contact) is COLLISION before any solve (:func:`start_collision`);
a start within ``clearance`` is planned from (node 0 has no rows). In reach mode the inverse-
kinematics solutions that keep the clearance are tried first (:func:`clear_first`), and each
solve starts from the first motion towards its terminal configuration that keeps the clearance at
the nodes (:func:`start_path`): straight in the joints, or through the midpoint with the lengths
retracted to a share RETRACTIONS of theirs (the robot pulls back and extends again); if none
does, the one that comes least close.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ctcr_planner.model import KinematicsError
from ctcr_planner.model.mesh import TriangleMesh

from .clearance import SLOT_TIERS, ClearanceSpec, mesh_field, point_arclengths, point_count
from .collision import backbone_clearance
from .result import PlanResult, PlanStatus, SolverState

SELECTION_MARGIN = 0.02         # [m] beyond clearance + radius: obstacles this near the guess are rows
CLEARANCE_RETRIES = 3
INFLATION = 1.5
REFINE_WINDOW = 2               # samples either side of a violation's arclength
ITERATION_LIMIT = 150           # per solve in reach mode (reach.REACH_ITERATION_LIMIT without obstacles)
ROW_MARGIN = 0.5                # the rows start at clearance (1 + ROW_MARGIN); the check asks half of it
RETRACTIONS = (1.0, 0.7, 0.4)   # length share at the midpoint of the candidate starts (1: straight)


@dataclass
class ObstacleRows:
    """The obstacles of one solve's clearance rows and the extra clearance [m] of each point at
    each node ((m+1) x points); ``selected`` are their indices in the scene, nearest first."""

    spec: ClearanceSpec
    selected: tuple
    primitives: list
    meshes: list
    extra: np.ndarray

    def parameters(self) -> np.ndarray:
        return self.spec.pack(self.primitives, self.meshes)


def _rows(scene, ranked, extra) -> ObstacleRows:
    """ObstacleRows of the scene obstacles ``ranked`` (indices, nearest first): every mesh, and
    the primitives in the smallest slot tier that holds them (the nearest SLOT_TIERS[-1] if more;
    the check sees the others)."""
    meshes = [i for i in ranked if isinstance(scene.obstacles[i], TriangleMesh)]
    primitives = [i for i in ranked if i not in meshes][:SLOT_TIERS[-1]]
    tier = next(t for t in SLOT_TIERS if t >= len(primitives))
    spec = ClearanceSpec(tier, tuple(mesh_field(scene.obstacles[i]) for i in meshes))
    return ObstacleRows(spec, tuple(primitives + meshes), [scene.obstacles[i] for i in primitives],
                        [scene.obstacles[i] for i in meshes], extra)


def _margin(planner, problem) -> float:
    return SELECTION_MARGIN + problem.clearance + float(planner.robot.outer_radii.max())


def _ranked_near(scene, points, margin, keep=()) -> list:
    """Indices of the obstacles within ``margin`` of the points (and ``keep``), nearest first."""
    bounds = scene.lower_bounds(points)
    chosen = set(np.flatnonzero(bounds < margin).tolist()) | set(keep)
    return sorted(chosen, key=lambda i: bounds[i])


def select(planner, problem, start_point) -> ObstacleRows:
    """Step 1 of the module docstring for a start point (a primal w or a SolverState)."""
    w = start_point.w if isinstance(start_point, SolverState) else start_point
    Y, _, X = planner.variables.unpack(w)
    points = list(planner.verifier.node_positions(Y.T, X))
    points += [problem.target_position[None, :]]
    if problem.path_positions is not None:
        points.append(problem.path_positions)
    ranked = _ranked_near(problem.obstacles, np.vstack(points), _margin(planner, problem))
    extra = np.full((planner.intervals + 1, point_count(planner.model.n_samples)),
                    ROW_MARGIN * problem.clearance)
    return _rows(problem.obstacles, ranked, extra)


def refined(planner, problem, rows: ObstacleRows, result: PlanResult) -> ObstacleRows:
    """Step 3 of the module docstring: the selection widened by the obstacles near the plan and
    the points near each violation raised."""
    scene, m = problem.obstacles, planner.intervals
    points = np.vstack([b.r for b in result.backbones])
    keep = set(rows.selected) | {v.obstacle for v in result.collisions}
    ranked = _ranked_near(scene, points, _margin(planner, problem), keep)
    extra = rows.extra.copy()
    for violation in result.collisions:
        first = int(np.floor(violation.t * m + 1e-9))
        for k in {first, first + 1} & set(range(1, m + 1)):
            s = point_arclengths(result.backbones[k].s)
            window = REFINE_WINDOW * float(np.max(np.diff(result.backbones[k].s)))
            near = np.abs(s - violation.s) <= window
            extra[k, near] += INFLATION * (problem.clearance - violation.value)
    return _rows(scene, ranked, extra)


def run(planner, problem, start_point, callback, budget, iteration_limit, reserve,
        terminal_controls=None) -> PlanResult:
    """The solves of one start among obstacles (module docstring, steps 1-4); ``terminal_controls``:
    y(t_m) fixed in each (``Planner.solve_once``)."""
    tic = time.perf_counter()
    rows = select(planner, problem, start_point)
    for attempt in range(CLEARANCE_RETRIES + 1):
        built = planner.built_nlp(problem, rows.spec)
        budget.deadline += time.perf_counter() - tic   # the limit covers solving, not builds
        if isinstance(start_point, SolverState) and start_point.key != built.key:
            start_point = start_point.w   # another NLP's point: a primal start
        result = planner.solve_once(built, problem, start_point, callback, budget, iteration_limit,
                                    reserve, rows, terminal_controls)
        if (result.status != PlanStatus.COLLISION or not result.collisions
                or attempt == CLEARANCE_RETRIES or budget.remaining() <= reserve):
            break
        tic = time.perf_counter()
        rows = refined(planner, problem, rows, result)
        start_point = result.solver_state.w   # primal: a warm start's small mu fits raised bounds badly
    if attempt:
        result.message += f" (after {attempt} clearance refinement(s))"
    return result


def start_path(planner, built, problem, initial, y_end) -> np.ndarray:
    """The start w of a solve towards ``y_end`` (module docstring): the first candidate whose
    node backbones (samples) keep the clearance, else the one with the largest clearance."""
    n, y0, best = planner.robot.n_tubes, problem.initial_controls, None
    radii = None
    for share in RETRACTIONS:
        via = None if share == 1.0 else np.concatenate([share * (y0[:n] + y_end[:n]) / 2,
                                                        (y0[n:] + y_end[n:]) / 2])
        w = planner.interpolated_start(built, problem, initial, y_end, via)
        Y, _, X = planner.variables.unpack(w)
        lowest = np.inf
        for points in planner.verifier.node_positions(Y.T[1:], X[1:]):
            if radii is None:
                radii = np.full(len(points), float(planner.robot.outer_radii.max()))
            lowest = min(lowest, problem.obstacles.clearance(points, radii).value)
        if lowest >= problem.clearance:
            return w
        if best is None or lowest > best[0]:
            best = (lowest, w)
    return best[1]


def start_collision(planner, problem, initial) -> PlanResult | None:
    """COLLISION if the start configuration's backbone touches or penetrates an obstacle."""
    found = backbone_clearance(planner.robot, problem.obstacles, initial)
    if found.value > 0:
        return None
    return PlanResult(PlanStatus.COLLISION,
                      f"the start configuration is in collision: obstacle {found.obstacle} is "
                      f"{-1e3 * found.value:.3f} mm inside the robot's surface at s = "
                      f"{found.s:.4f} m; not planned from", request_id=problem.request_id,
                      length_unit=problem.length_unit, min_clearance=found.value)


def clear_first(planner, problem, solutions):
    """The IK solutions whose backbone keeps ``problem.clearance`` first, then the others (each
    in its order), lazily."""
    deferred = []
    for solution in solutions:
        try:
            backbone = planner.model.solve(solution.controls, beta0=solution.beta0)
            clear = backbone_clearance(planner.robot, problem.obstacles, backbone).value
        except KinematicsError:
            clear = -np.inf
        if clear >= problem.clearance:
            yield solution
        else:
            deferred.append(solution)
    yield from deferred

