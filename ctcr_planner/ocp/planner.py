"""The planner: build the NLP of (17) once, solve many requests with IPOPT, verify every answer.

Usage::

    from ctcr_planner.model import load_robot
    from ctcr_planner.ocp import Planner, PlannerOptions, PlanProblem, Weights

    planner = Planner(load_robot("config/robots/table1.yaml"), intervals=10)
    result = planner.solve(problem)                               # cold start
    result2 = planner.solve(problem2, warm_start=result)          # same built NLP, warm start
    result3 = planner.solve(problem, callback=on_iteration, time_limit=0.5)

``Planner.solve(problem, warm_start=None, callback=None, time_limit=None) -> PlanResult`` never
raises for a bad request: it returns status INVALID_REQUEST with the reason. A warm start from
another y(0) is moved to the problem's (``warm.py``: streaming replanning). The callback receives
a :class:`SolveProgress` after every IPOPT iteration; returning True (or PlanStatus.CANCELLED)
stops the solve with CANCELLED, returning PlanStatus.PREEMPTED stops it with PREEMPTED.

One NLP (and its two IPOPT instances, cold and warm start) is built per J2 measure (m is fixed
per Planner); all other request data, the FTL reference y_FTL of (13) included, are NLP parameters
or bounds (:meth:`Planner.nlp_arguments`).

Threads: ``solve`` is not re-entrant. A solve keeps per-request state (callback, bounds, deadline,
stop status) on the shared built NLP's iteration monitor, and CasADi solver instances are not
thread-safe, so one Planner must not run two solves at once (planner_node solves on one worker
thread); use one Planner per thread for parallel solves (with ``share_builds=True`` they share
one transcription; test_ocp_planner solves with two such Planners at once).

Time limit: IPOPT's own ``max_wall_time`` is fixed when the solver is built, so the per-request
limit is checked in IPOPT's intermediate callback (the same per-iteration granularity as
``max_wall_time``); ``PlannerOptions.max_wall_time`` remains IPOPT's hard backstop.

Obstacles (issue 21, ``PlanProblem.obstacles`` and ``clearance``): a start in contact is COLLISION;
every solve gets clearance rows for the obstacles near its guess, and the verifier checks the
motion between the nodes against the whole scene (``avoidance``, ``clearance``, ``collision``).
The NLP with the rows is one per slot tier and mesh shape (the obstacles are parameters).

Modules of a solve: ``solver`` (IPOPT options, iteration monitor, built instances), ``reach``
(CONSTRAINT mode: IK starts, fallback, UNREACHABLE), ``avoidance`` (obstacles: selection,
refinement), ``verification`` (forward kinematics at every node, stability continuation check,
clearance check, tolerances, status), ``problem`` (request validation).
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np

from ctcr_planner.model import KinematicsError, KinematicsModel, Robot, shared_model
from ctcr_planner.model import compiled as compiled_numerics

from . import avoidance, reach
from .clearance import ClearanceSpec, point_radii
from .grid import resample_directions, resample_in_time, time_nodes
from .ik import IkSearch, IkSolution, InverseKinematics, angle_between
from .nlp import TranscribedOcp, VariableLayout, shared_transcription
from .problem import (InvalidProblem, OrientationMode, PlanProblem, TerminalMode, VolumeMeasure,
                      check_intervals, validate_problem)
from .result import PlanResult, PlanStatus, SolverState
from .solver import Budget, BuiltNlp, PlannerOptions
from .verification import PlanVerifier, can_snap, tangent_error
from .warm import moved_warm_start


class Planner:
    """Optimal-control planner for one robot and m pseudo-time intervals (section 5).

    ``Planner(robot, intervals=10, options=None, share_builds=False)``; ``solve(problem,
    warm_start=None, callback=None, time_limit=None) -> PlanResult``. ``model`` is the
    KinematicsModel used both in the NLP and for the verification; ``build_count`` counts NLP
    builds (cache misses). With ``share_builds`` the model and the transcriptions (the symbolic
    work) come from the process-wide caches ``shared_model`` and ``shared_transcription``:
    further Planners of the same robot, options, m and J2 measure only build their own IPOPT
    instances, 0.03-0.04 s of CPU instead of 0.44-0.94 s (Table 1 robot, m = 5 and 10).
    planner_node shares; benchmarks that time builds keep the default.
    """

    def __init__(self, robot: Robot, intervals: int = 10, options: PlannerOptions | None = None,
                 share_builds: bool = False):
        self.robot = robot
        self.intervals = check_intervals(intervals)   # InvalidProblem, a ValueError
        self.options = options or PlannerOptions()
        self.share_builds = share_builds
        make_model = shared_model if share_builds else KinematicsModel
        self.model = make_model(robot, intervals_per_segment=self.options.intervals_per_segment,
                                substeps=self.options.substeps)
        self._built: dict[tuple, BuiltNlp] = {}
        self.variables = VariableLayout(2 * robot.n_tubes, self.model.nx, self.model.n_nodes,
                                        self.intervals)
        self._ik: InverseKinematics | None = None
        self.build_count = 0
        self.verifier = PlanVerifier(self.model, self.options)
        self.can_snap = can_snap(robot)

    # ---- public ----------------------------------------------------------------------------------

    def solve(self, problem: PlanProblem, warm_start: PlanResult | None = None, callback=None,
              time_limit: float | None = None) -> PlanResult:
        """Solve one request; see the module docstring for statuses, callback and warm start.

        Never raises for a bad request (status INVALID_REQUEST with the reason). Not re-entrant:
        one solve at a time per Planner (module docstring, Threads)."""
        start = time.perf_counter()
        try:
            problem = validate_problem(problem, self.robot, self.intervals)
            initial = self._initial_backbone(problem)
            collision = avoidance.start_collision(self, problem, initial) if problem.obstacles else None
            if collision is not None:
                return collision
            limit = self._time_limit(time_limit)
            built = self.built_nlp(problem)
            state = self._warm_state(warm_start, built, problem, initial)
        except InvalidProblem as exc:
            return _rejected(problem, exc)
        budget = Budget(limit, time.perf_counter() + limit)   # the limit covers solving, not builds
        terminals, reference = reach.terminals_and_reference(self, problem, budget)
        problem = dataclasses.replace(problem, reference_controls=reference)
        if problem.terminal_mode == TerminalMode.CONSTRAINT:
            result = reach.reach(self, built, problem, initial, state, terminals, callback, budget)
        else:
            start_point = state if state is not None else self.interpolated_start(
                built, problem, initial, problem.initial_controls)
            result = self.run(built, problem, start_point, callback, budget)
        result.reference_controls = problem.reference_controls
        result.message += f" (total {time.perf_counter() - start:.3f} s incl. verification)"
        return result

    def inverse_kinematics(self, problem: PlanProblem, deadline: float = np.inf,
                           follow_the_leader: bool = False) -> list[IkSolution]:
        """Terminal configurations for the problem's target (:class:`InverseKinematics` on this
        planner's model, from y(0), in the problem's tolerances and length unit): the reaching
        ones nearest y(0) first, or the single nearest reachable pose. ``deadline``: a
        time.monotonic() after which no further start is tried; ``follow_the_leader``: only
        follow-the-leader configurations. Raises InvalidProblem."""
        problem = validate_problem(problem, self.robot, self.intervals)
        search = self.ik_search(problem, deadline, follow_the_leader)
        reaching = sorted(itertools.islice(search, 3), key=lambda solution: solution.distance)
        return reaching or ([search.nearest] if search.nearest is not None else [])

    def ik_search(self, problem: PlanProblem, deadline: float, follow_the_leader: bool) -> IkSearch:
        """The lazy multi-start IK search of the problem's target from y(0) (``ik.py``)."""
        if self._ik is None:
            self._ik = InverseKinematics(self.model)
        return self._ik.search(problem.initial_controls, problem.target_position,
                               problem.orientation_mode, problem.target_tangent,
                               problem.target_quaternion, problem.position_tolerance,
                               problem.orientation_tolerance, problem.length_unit, deadline=deadline,
                               follow_the_leader=follow_the_leader)

    def built_nlp(self, problem: PlanProblem, clearance: ClearanceSpec | None = None) -> BuiltNlp:
        """The built NLP for the problem's J2 measure and terminal mode (m is the Planner's) and
        the clearance rows of ``clearance``: built on first use, then cached; targets, paths,
        weights, initial controls, y_FTL and the obstacles do not enter the key. Its ``key`` (m,
        J2 measure, terminal mode, margin rows, clearance spec) identifies it for warm starts."""
        key = (self.intervals, VolumeMeasure(problem.volume_measure),
               TerminalMode(problem.terminal_mode), self._margin_rows(problem), clearance)
        if key not in self._built:
            transcribe = shared_transcription if self.share_builds else TranscribedOcp
            ocp = transcribe(self.model, self.intervals, key[1],
                             key[2] == TerminalMode.CONSTRAINT, key[3], clearance,
                             compiled_numerics.requested(self.options.compiled))
            self._built[key] = BuiltNlp(ocp, self.options, key)
            self.build_count += 1
        return self._built[key]

    def _margin_rows(self, problem: PlanProblem) -> bool:
        """The NLP has the margin rows: guard on and a robot that can snap (module docstring)."""
        return bool(problem.stability_guard) and self.can_snap

    def nlp_arguments(self, problem: PlanProblem) -> dict:
        """Numeric arguments p, lbx, ubx, lbg, ubg of ``built_nlp(problem)`` for a request, as a
        solve passes them to IPOPT (for benchmarks and tests that call the NLP directly).
        Raises InvalidProblem for a request that ``solve`` would reject."""
        problem = validate_problem(problem, self.robot, self.intervals)
        return self._arguments(self.built_nlp(problem), problem)

    # ---- steps of a solve --------------------------------------------------------------------------

    def _time_limit(self, time_limit) -> float:
        limit = self.options.time_limit if time_limit is None else time_limit
        try:
            limit = float(limit)
        except (TypeError, ValueError) as exc:
            raise InvalidProblem(f"time_limit must be a number of seconds, got {time_limit!r}") from exc
        if not limit > 0:   # NaN included
            raise InvalidProblem(f"time_limit must be > 0 s, got {limit}")
        return limit

    def _initial_backbone(self, problem: PlanProblem):
        try:
            initial = (self.model.solve(problem.initial_controls) if problem.initial_beta0 is None
                       else self.model.solve(problem.initial_controls, beta0=problem.initial_beta0))
        except KinematicsError as exc:
            raise InvalidProblem(f"initial_controls: no equilibrium found ({exc})") from exc
        if problem.cone_half_angle > 0:
            angle = angle_between(initial.tip_tangent, problem.cone_axis)
            if angle > problem.cone_half_angle:
                raise InvalidProblem(
                    f"the initial tip tangent is {np.degrees(angle):.3f} deg from cone_axis, outside "
                    f"the cone of half angle {np.degrees(problem.cone_half_angle):.3f} deg (16)")
        return initial

    def _warm_state(self, warm_start, built: BuiltNlp, problem, initial) -> SolverState | None:
        """The warm start's state, moved to the problem's y(0) if it started elsewhere (warm.py)."""
        if warm_start is None:
            return None
        state = getattr(warm_start, "solver_state", None)
        if state is None:
            raise InvalidProblem("warm_start: the given result carries no solver state")
        if state.key != built.key or np.size(state.w) != built.ocp.variables.size:
            raise InvalidProblem(f"warm_start: result of another NLP (m, J2 measure, terminal mode) = "
                                 f"{state.key}, "
                                 f"this request needs {built.key} (of this planner's robot)")
        return moved_warm_start(self, built, problem, initial, warm_start)

    def _arguments(self, built: BuiltNlp, problem: PlanProblem, obstacles=None) -> dict:
        """p and the bounds; ``obstacles`` (avoidance.ObstacleRows) for an NLP with clearance rows."""
        lbx, ubx, lbg, ubg = self._bounds(built, problem, obstacles)
        return {"p": self._parameters(built, problem, obstacles), "lbx": lbx, "ubx": ubx,
                "lbg": lbg, "ubg": ubg}

    def _parameters(self, built: BuiltNlp, problem: PlanProblem, obstacles=None) -> np.ndarray:
        """p of the request; without y_FTL (then lambda2 = 0 for the FTL deviation) the reference
        entries stay 0, the FTL configuration with all L = 0 and theta = 0."""
        m, w = self.intervals, problem.weights
        mode = OrientationMode(problem.orientation_mode)
        nodes = m + 1
        path = (np.zeros((nodes, 3)) if problem.path_positions is None
                else resample_in_time(problem.path_positions, m))
        tangents = (np.zeros((nodes, 3)) if problem.path_tangents is None
                    else resample_directions(problem.path_tangents, m))
        values = {
            "weights": [w.lambda0, w.lambda1, w.lambda2, w.lambda3],
            "path_orientation_weight": w.orientation,
            "quaternion_weight": w.orientation if mode == OrientationMode.FULL else 0.0,
            "tangent_weight": w.orientation if mode == OrientationMode.TANGENT else 0.0,
            "unit": problem.length_unit,
            "distance_smoothing": problem.distance_smoothing,
            "target_position": problem.target_position,
        }
        if mode == OrientationMode.FULL:
            values["target_quaternion"] = problem.target_quaternion
        if mode == OrientationMode.TANGENT:
            values["target_tangent"] = problem.target_tangent
        if problem.cone_half_angle > 0:
            values["cone_axis"] = problem.cone_axis
        if problem.reference_controls is not None:
            values["reference_controls"] = problem.reference_controls
        if built.ocp.clearance is not None:
            values["obstacles"] = obstacles.parameters()
        return built.ocp.parameters.pack(values, path, tangents)

    def _bounds(self, built: BuiltNlp, problem: PlanProblem, obstacles=None):
        """lbx, ubx (y(t_0) fixed, L >= 0) and lbg, ubg (BVP = 0, (9), (16) off at node 0, the
        reach rows bound at node m in CONSTRAINT mode and free elsewhere, the clearance rows at
        t_1..t_m >= radius + clearance + the rows' extra, (18) = 0)."""
        ocp, m, n = built.ocp, self.intervals, self.robot.n_tubes
        V = ocp.variables
        lbx, ubx = np.full(V.size, -np.inf), np.full(V.size, np.inf)
        for k in range(1, m + 1):
            lbx[V.controls_index(k).start:V.controls_index(k).start + n] = 0.0
        lbx[V.controls_index(0)] = ubx[V.controls_index(0)] = problem.initial_controls
        if problem.stability_guard:
            # Node 0 on the robot's actual branch (issue 16): controls alone do not say which.
            states = slice(V.controls_index(0).stop, V.nz)
            lbx[states] = ubx[states] = np.ravel(self._initial_backbone(problem).X, order="F")
        node_lb, node_ub = np.zeros(ocp.n_node_rows), np.zeros(ocp.n_node_rows)
        node_lb[ocp.rows["lengths"]], node_ub[ocp.rows["lengths"]] = -np.inf, ocp.max_tube_lengths
        node_lb[ocp.rows["cone"]] = (np.cos(problem.cone_half_angle) if problem.cone_half_angle > 0
                                     else -np.inf)
        node_ub[ocp.rows["cone"]] = np.inf
        if ocp.terminal_constraint:
            reach_rows = slice(ocp.rows["terminal_position"].start,
                               ocp.rows["terminal_quaternion"].stop)
            node_lb[reach_rows], node_ub[reach_rows] = -np.inf, np.inf
        if ocp.stability_rows:
            node_lb[ocp.rows["stability"]] = problem.stability_margin
            node_ub[ocp.rows["stability"]] = np.inf
        first_lb, first_ub = node_lb.copy(), node_ub.copy()
        first_lb[ocp.rows["residual"].stop:], first_ub[ocp.rows["residual"].stop:] = -np.inf, np.inf
        last_lb, last_ub = node_lb.copy(), node_ub.copy()
        if problem.terminal_mode == TerminalMode.CONSTRAINT:
            reach.reach_bounds(ocp, problem, last_lb, last_ub)
        rates = np.zeros(ocp.rate_rows.stop - ocp.rate_rows.start)
        lbg = np.concatenate([first_lb, np.tile(node_lb, m - 1), last_lb, rates])
        ubg = np.concatenate([first_ub, np.tile(node_ub, m - 1), last_ub, rates])
        if ocp.clearance is not None:
            radii = point_radii(self.robot, self.model.n_samples) + problem.clearance
            for k in range(1, m + 1):
                rows = ocp.rows["clearance"]
                lbg[k * ocp.n_node_rows + rows.start:k * ocp.n_node_rows + rows.stop] = (
                    radii + obstacles.extra[k])
                ubg[k * ocp.n_node_rows + rows.start:k * ocp.n_node_rows + rows.stop] = np.inf
        return lbx, ubx, lbg, ubg

    def interpolated_start(self, built: BuiltNlp, problem: PlanProblem, initial, y_end,
                           via=None) -> np.ndarray:
        """w of the motion y(t) = y(0) + t (y_end - y(0)) (through ``via`` at t = 1/2 if given,
        piecewise linear) with the equilibria at the nodes (forward kinematics, each node
        warm-started from the previous one; the sweep's guess where it fails). y_end = y(0) is
        the constant start of penalty mode."""
        m, y0 = self.intervals, problem.initial_controls
        t = time_nodes(m)[None, :]
        if via is None:
            Y = y0[:, None] + (np.asarray(y_end, float) - y0)[:, None] * t
        else:
            y_end, via = np.asarray(y_end, float), np.asarray(via, float)
            Y = np.where(t <= 0.5, y0[:, None] + (via - y0)[:, None] * 2 * t,
                         via[:, None] + (y_end - via)[:, None] * (2 * t - 1))
        X = [initial.X]
        if np.array_equal(y_end, y0):   # the constant start: every node is y(0)'s equilibrium
            return built.ocp.variables.pack(Y, np.zeros((y0.size, m)), X * (m + 1))
        for k in range(1, m + 1):
            try:
                X.append(self.model.solve(Y[:, k], X0=X[-1]).X)
            except KinematicsError:
                X.append(self.model.initial_guess(Y[:, k]))
        return built.ocp.variables.pack(Y, m * np.diff(Y, axis=1), X)

    def interpolated_plan(self, built: BuiltNlp, problem: PlanProblem, initial, y_end) -> PlanResult:
        """The straight-line motion to y_end as a verified plan (reach mode's last resort):
        SUCCEEDED if verified and within the tolerances, else SOLVER_ERROR."""
        w = self.interpolated_start(built, problem, initial, y_end)
        p = self._parameters(built, problem)
        stats = {"iter_count": 0, "return_status": "Solve_Succeeded"}
        result = self._result(built, problem, p, w, stats, 0.0)
        return self.verifier.classify(result, built.ocp.variables.unpack(w)[2], "Solve_Succeeded",
                                      None, problem, 0.0)

    def run(self, built: BuiltNlp, problem: PlanProblem, start_point, callback, budget: Budget,
            iteration_limit: int | None = None, reserve: float = 0.0,
            terminal_controls=None) -> PlanResult:
        """The solve of one start: :meth:`solve_once`, or among obstacles ``avoidance.run``
        (``terminal_controls``: y(t_m) fixed, as in :meth:`solve_once`)."""
        if problem.obstacles:
            return avoidance.run(self, problem, start_point, callback, budget, iteration_limit,
                                 reserve, terminal_controls)
        return self.solve_once(built, problem, start_point, callback, budget, iteration_limit,
                               reserve, terminal_controls=terminal_controls)

    def solve_once(self, built: BuiltNlp, problem: PlanProblem, start_point, callback,
                   budget: Budget, iteration_limit: int | None = None, reserve: float = 0.0,
                   obstacles=None, terminal_controls=None) -> PlanResult:
        """One IPOPT solve from ``start_point``: a SolverState (warm start) or a primal w;
        ``iteration_limit`` stops it earlier than IPOPT's max_iter (SOLVER_ERROR); it stops
        ``reserve`` seconds before the budget's deadline; ``obstacles`` the clearance rows'
        obstacles (avoidance.ObstacleRows) if ``built`` has them; ``terminal_controls``: y(t_m)
        fixed by its bounds (reach mode's fixed-terminal attempt, ``reach.fixed_terminal_plan``)."""
        ocp = built.ocp
        arguments = self._arguments(built, problem, obstacles)
        if terminal_controls is not None:
            last = ocp.variables.controls_index(self.intervals)
            arguments["lbx"][last] = arguments["ubx"][last] = terminal_controls
        if isinstance(start_point, SolverState):
            solver = built.warm
            start = {"x0": start_point.w, "lam_x0": start_point.lam_x, "lam_g0": start_point.lam_g}
        else:
            solver, start = built.cold, {"x0": start_point}
        built.monitor.begin(callback, arguments["lbg"], arguments["ubg"],
                            max(budget.remaining() - reserve, 0.0),
                            iteration_limit)
        tic = time.perf_counter()
        solution = solver(**arguments, **start)
        solve_time = time.perf_counter() - tic
        stats = solver.stats()
        w = np.asarray(solution["x"]).ravel()
        result = self._result(built, problem, arguments["p"], w, stats, solve_time)
        result.solver_state = SolverState(built.key, w, np.asarray(solution["lam_x"]).ravel(),
                                          np.asarray(solution["lam_g"]).ravel())
        states = ocp.variables.unpack(w)[2]
        return self.verifier.classify(result, states, stats["return_status"],
                                      built.monitor.stop_status, problem, budget.limit,
                                      iteration_limit)

    def _result(self, built: BuiltNlp, problem: PlanProblem, p, w, stats, solve_time) -> PlanResult:
        ocp = built.ocp
        J, M1, J1, J2, J3, tip_r, tip_d3 = (np.asarray(v) for v in ocp.report(w, p))
        J, M1, J1, J2, J3 = (float(v.item()) for v in (J, M1, J1, J2, J3))
        if problem.path_positions is None:
            J1 = 0.0
        if problem.volume_measure == VolumeMeasure.FTL_DEVIATION and problem.reference_controls is None:
            J2 = float("nan")
        Y, V, _ = ocp.variables.unpack(w)
        # IPOPT relaxes bounds by ~1e-8 relative (bound_relax_factor): project L >= 0 (9) exactly.
        Y[:self.robot.n_tubes] = np.maximum(Y[:self.robot.n_tubes], 0.0)
        return PlanResult(
            final_tip_position=tip_r[:, -1].copy(),
            status=PlanStatus.SOLVER_ERROR, message="", request_id=problem.request_id,
            objective=J, M1=M1, J1=J1, J2=J2, J3=J3,
            tip_position_error=float(np.linalg.norm(tip_r[:, -1] - problem.target_position)),
            tip_tangent_error=tangent_error(problem, tip_d3[:, -1]),
            iterations=int(stats["iter_count"]), solve_time=solve_time,
            times=time_nodes(self.intervals), controls=Y.T.copy(), rates=V.T.copy(),
            length_unit=problem.length_unit, backbones=None)

def _rejected(problem, exc: InvalidProblem) -> PlanResult:
    """The INVALID_REQUEST result; must not raise whatever the (invalid) problem holds."""
    try:
        unit = float(getattr(problem, "length_unit", 1.0))
    except (TypeError, ValueError):
        unit = 1.0
    if not (np.isfinite(unit) and unit > 0):
        unit = 1.0
    try:
        request_id = str(getattr(problem, "request_id", ""))
    except Exception:   # noqa: BLE001 - a request id whose __str__ fails: report without it
        request_id = ""
    return PlanResult(PlanStatus.INVALID_REQUEST, str(exc), request_id=request_id, length_unit=unit)
