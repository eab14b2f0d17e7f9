"""The planner: build the NLP of (17) once, solve many requests with IPOPT, verify every answer.

Usage::

    from ctcr_planner.model import load_robot
    from ctcr_planner.ocp import Planner, PlannerOptions, PlanProblem, Weights

    planner = Planner(load_robot("config/robots/table1.yaml"), intervals=10)
    result = planner.solve(problem)                               # cold start
    result2 = planner.solve(problem2, warm_start=result)          # same built NLP, warm start
    result3 = planner.solve(problem, callback=on_iteration, time_limit=0.5)

``Planner.solve(problem, warm_start=None, callback=None, time_limit=None) -> PlanResult`` never
raises for a bad request: it returns status INVALID_REQUEST with the reason. The callback receives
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

Verification: after IPOPT converges, the stand-alone forward kinematics ``model.solve`` is run at
every node from the NLP's state; if it fails or its backbone differs from the NLP's by more than
``verification_tolerance`` the result is SOLVER_ERROR, never a silent plan. A verified plan is
SUCCEEDED only if its tip ends within ``position_tolerance`` (and, in CONSTRAINT mode, within
``orientation_tolerance``), otherwise UNREACHABLE, whatever the weights.

Reach (``TerminalMode.CONSTRAINT``): the target is a constraint at t_m (``_reach_bounds``, 1 %
inside the tolerances), in an NLP of its own (penalty-mode solves keep the NLP without these rows).
Terminal configurations come from the multi-start inverse kinematics (``ik.py``), searched lazily:
first the follow-the-leader configuration that reaches the target (position targets with a derived
y_FTL), then the general solutions nearest y(0). Each attempt starts IPOPT from y(t) interpolated
linearly from y(0) to a terminal configuration, with the equilibria at the nodes (a feasible
start), and is stopped after REACH_ITERATION_LIMIT iterations; at most MAX_REACH_ATTEMPTS attempts,
then the verified straight-line motion to the first solution is the plan. A target no IK start
reaches (searched within IK_TIME_SHARE of the time limit) is UNREACHABLE, planned to the nearest
reachable pose. The time limit covers the whole request.

Stability (issue 16; ``PlanProblem.stability_guard``, on by default): three parts.

* Margin rows det G(s_j) >= delta (``PlanProblem.stability_margin``) at t_1..t_m and every backbone
  sample of the segments with >= 2 tubes, SX rows of the node function with exact derivatives, in
  an NLP variant of their own (``TranscribedOcp(stability_rows=True)``). They are left out (the
  paper's NLP) for robots that cannot snap within their length limits (:func:`can_snap`): one
  tube, or two tubes with c l_2,max^2 <= pi^2/4 (Gilbert et al. 2016: two tubes of constant planar
  precurvature have several equilibria iff the overlap exceeds the critical length where
  cos(sqrt(c) L) = 0 on the straight-opposed branch). For N >= 3 there is no such closed form, so
  the rows are always used.
* Node 0 pinned: its BVP state X_0 is fixed by its bounds to the robot's actual equilibrium at y(0)
  (forward kinematics from ``PlanProblem.initial_beta0`` if given, else the stable branch).
* Continuation check (:meth:`Planner._continuation_check`): after verification the interpolated
  controls are followed with ``continuation_substeps`` warm-started forward-kinematics steps per
  interval, halved where the branch is steep (``model.continuation.follow``); they must converge,
  stay on the stable branch (no snap, also where the next node's equilibrium is unique), keep
  margin >= delta / 2 and arrive at the next node's state (within ``continuation_tolerance``). The NLP nodes' own margins (from the NLP states, so an
  unstable node state is seen even where the FK would switch branches) must be >= delta / 2 too.
  Failing that, the result is UNSTABLE. Without the guard the check still runs with threshold 0
  (a plan that leaves the stable branch is never SUCCEEDED). ``PlanResult.stability_margin``
  is the minimum over the nodes and steps.

Reference: a request with the FTL deviation (13), lambda2 > 0 and no y_FTL gets the
follow-the-leader configuration that reaches the target position, nearest y(0); without one (an
orientation target, or none found), the nearest FTL configuration of the first IK solution
(``nearest_follow_the_leader``). ``PlanResult.reference_controls`` holds the y_FTL used.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ctcr_planner.model import KinematicsError, KinematicsModel, Robot, shared_model
from ctcr_planner.model.continuation import follow
from ctcr_planner.model.equations import directors
from ctcr_planner.model.ftl import nearest_follow_the_leader

from .grid import resample_directions, resample_in_time, time_nodes
from .ik import (IkSearch, IkSolution, InverseKinematics, angle_between, beyond_reach,
                 orientation_error)
from .nlp import TranscribedOcp, shared_transcription
from .problem import (InvalidProblem, OrientationMode, PlanProblem, TerminalMode, VolumeMeasure,
                      check_intervals, validate_problem)
from .result import PlanResult, PlanStatus, SolveProgress, SolverState

# IPOPT settings, chosen by measurement on the section 6 examples (bench/ocp.py, closing note).
# tol / constr_viol_tol: the BVP residuals are in m and rad, so the default constr_viol_tol of 1e-4
# would leave the robot visibly off its equilibrium; 1e-10 gives node states that the stand-alone
# forward kinematics reproduces to ~1e-10 m. mu_strategy adaptive: 12-15 iterations on 6.1 where
# the monotone (Fiacco-McCormick) rule needs 16-18, and up to 256 for lambda2 = 200.
IPOPT_OPTIONS = {
    "tol": 1e-8,
    "constr_viol_tol": 1e-10,
    "acceptable_tol": 1e-6,
    "mu_strategy": "adaptive",
    "linear_solver": "mumps",
    "hessian_approximation": "exact",
    "print_level": 0,
    "sb": "yes",
}
# The reach constraint's radius and angle are this fraction inside the request's tolerances: the other
# terms of (17) press the tip onto the constraint's boundary, where IPOPT may leave it outside by its
# constraint tolerance and bound relaxation (~1e-6 relative), and the discretised model's tip differs
# from the exact BVP's by up to ~3e-6 m (4 RK4 steps per segment, Table 1 robot at full length,
# against scipy in test_reach): 1 % of a 1 mm tolerance covers both.
REACH_TIGHTENING = 1e-2
# Share of a request's time limit that reach mode's inverse-kinematics multi-start may use.
IK_TIME_SHARE = 0.3
# Reach mode: at most this many IPOPT solves per request (one per start), each stopped after this
# many iterations: from a feasible start the section 6 weights converge in 7-40 iterations
# (bench/reach.py), and a solve that has not converged by then rarely does within a time limit.
MAX_REACH_ATTEMPTS = 3
REACH_ITERATION_LIMIT = 60
# Reach mode's IPOPT attempts stop this share of the time limit before it, so that the iteration
# in progress and the straight-line fallback (forward kinematics and verification at every node)
# end within the limit also on a loaded machine (bench/reach.py: up to 0.19 s over 3 s without).
FALLBACK_RESERVE = 0.1
# Warm start from a previous primal-dual point: start close to the central path.
IPOPT_WARM_START_OPTIONS = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "warm_start_bound_push": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}


@dataclass
class PlannerOptions:
    """Numerical options of a :class:`Planner`.

    intervals_per_segment, substeps: the kinematics discretisation (``KinematicsModel`` options).
    One shooting interval of 4 RK4 steps per segment keeps the tip within ~1e-7 m of the converged
    BVP solution on the Table 1 robot at half the per-node work of the model's default (8 steps).
    max_iterations, max_wall_time: IPOPT limits; time_limit: default per-request wall-clock limit.
    verification_tolerance [m]: allowed backbone mismatch between the NLP and forward kinematics.
    continuation_substeps, continuation_tolerance [m]: forward-kinematics steps per interval of the
    stability continuation check and the allowed backbone mismatch where it arrives at a node.
    ipopt: extra IPOPT options overriding :data:`IPOPT_OPTIONS`.
    """

    intervals_per_segment: int = 1
    substeps: int = 4
    max_iterations: int = 1000
    max_wall_time: float = 600.0
    time_limit: float = 60.0
    verification_tolerance: float = 1e-7
    continuation_substeps: int = 5
    continuation_tolerance: float = 1e-6
    ipopt: dict = field(default_factory=dict)


class _IterationMonitor(ca.Callback):
    """IPOPT intermediate callback: reports progress and requests a stop (time limit or caller)."""

    def __init__(self, name: str, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "f": 1, "lam_p": np_}
        self.begin(None, np.zeros(ng), np.zeros(ng), np.inf)
        self.construct(name, {})

    def begin(self, callback, lbg, ubg, deadline, iteration_limit=None):
        self.callback, self.lbg, self.ubg, self.deadline = callback, lbg, ubg, deadline
        self.iteration_limit = np.inf if iteration_limit is None else iteration_limit
        self.iteration, self.stop_status, self.start = -1, None, time.perf_counter()

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        size = self._sizes[ca.nlpsol_out(i)]
        return ca.Sparsity.dense(size, 1) if size else ca.Sparsity(0, 0)

    def eval(self, arg):
        self.iteration += 1
        elapsed = time.perf_counter() - self.start
        if elapsed > self.deadline:
            self.stop_status = PlanStatus.TIME_LIMIT
            return [1]
        if self.iteration >= self.iteration_limit:
            self.stop_status = PlanStatus.SOLVER_ERROR
            return [1]
        if self.callback is not None:
            g = np.asarray(arg[ca.nlpsol_out().index("g")]).ravel()
            violation = float(np.max(np.maximum(self.lbg - g, g - self.ubg), initial=0.0))
            objective = float(arg[ca.nlpsol_out().index("f")])
            answer = self.callback(SolveProgress(self.iteration, objective, violation, elapsed))
            if answer:
                self.stop_status = (answer if isinstance(answer, PlanStatus)
                                    and answer in (PlanStatus.PREEMPTED, PlanStatus.CANCELLED)
                                    else PlanStatus.CANCELLED)
                return [1]
        return [0]


class _BuiltNlp:
    """One transcribed NLP with its cold- and warm-start IPOPT instances and its monitor."""

    def __init__(self, ocp: TranscribedOcp, options: PlannerOptions, key: tuple):
        self.key = key
        self.ocp = ocp
        self.monitor = _IterationMonitor(f"monitor_{id(self)}", self.ocp.variables.size,
                                         self.ocp.n_g, self.ocp.parameters.size)
        base = {**IPOPT_OPTIONS, "max_iter": options.max_iterations,
                "max_wall_time": options.max_wall_time, **options.ipopt}
        common = {**self.ocp.derivatives, "print_time": False, "iteration_callback": self.monitor}
        self.cold = ca.nlpsol("ocp_cold", "ipopt", self.ocp.nlp,
                              {**common, "ipopt": base})
        self.warm = ca.nlpsol("ocp_warm", "ipopt", self.ocp.nlp,
                              {**common, "ipopt": {**base, **IPOPT_WARM_START_OPTIONS}})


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
        self._built: dict[tuple[VolumeMeasure, TerminalMode], _BuiltNlp] = {}
        self._ik: InverseKinematics | None = None
        self.build_count = 0
        Xs, ys = ca.SX.sym("X", self.model.nx, self.model.n_nodes), ca.SX.sym("y", 2 * robot.n_tubes)
        self._backbone_positions = ca.Function(
            "backbone_positions", [Xs, ys], [self.model.backbone_expressions(Xs, ys)["r"]])
        self._jacobi_dets = ca.Function(
            "jacobi_dets", [Xs, ys], [self.model.jacobi_determinant_expressions(Xs, ys)])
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
            limit = self._time_limit(time_limit)
            built = self.built_nlp(problem)
            state = self._warm_state(warm_start, built)
        except InvalidProblem as exc:
            return _rejected(problem, exc)
        budget = _Budget(limit, time.perf_counter() + limit)   # the limit covers solving, not builds
        terminals, reference = self._terminals_and_reference(problem, budget)
        problem = dataclasses.replace(problem, reference_controls=reference)
        if problem.terminal_mode == TerminalMode.CONSTRAINT:
            result = self._reach(built, problem, initial, state, terminals, callback, budget)
        else:
            start_point = state if state is not None else self._interpolated_start(
                built, problem, initial, problem.initial_controls)
            result = self._run(built, problem, start_point, callback, budget)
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
        search = self._ik_search(problem, deadline, follow_the_leader)
        reaching = sorted(itertools.islice(search, 3), key=lambda solution: solution.distance)
        return reaching or ([search.nearest] if search.nearest is not None else [])

    def _ik_search(self, problem: PlanProblem, deadline: float, follow_the_leader: bool) -> IkSearch:
        if self._ik is None:
            self._ik = InverseKinematics(self.model)
        return self._ik.search(problem.initial_controls, problem.target_position,
                               problem.orientation_mode, problem.target_tangent,
                               problem.target_quaternion, problem.position_tolerance,
                               problem.orientation_tolerance, problem.length_unit, deadline=deadline,
                               follow_the_leader=follow_the_leader)

    def built_nlp(self, problem: PlanProblem) -> _BuiltNlp:
        """The built NLP for the problem's J2 measure and terminal mode (m is the Planner's):
        built on first use, then cached; targets, paths, weights, initial controls and y_FTL do
        not enter the key. Its ``key`` (m, J2 measure, terminal mode) identifies it for warm
        starts."""
        measure = VolumeMeasure(problem.volume_measure)
        terminal = TerminalMode(problem.terminal_mode)
        rows = self._margin_rows(problem)
        if (measure, terminal, rows) not in self._built:
            transcribe = shared_transcription if self.share_builds else TranscribedOcp
            ocp = transcribe(self.model, self.intervals, measure, terminal == TerminalMode.CONSTRAINT,
                             rows)
            self._built[measure, terminal, rows] = _BuiltNlp(
                ocp, self.options, (self.intervals, measure, terminal, rows))
            self.build_count += 1
        return self._built[measure, terminal, rows]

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

    def _warm_state(self, warm_start, built: _BuiltNlp) -> SolverState | None:
        if warm_start is None:
            return None
        state = getattr(warm_start, "solver_state", None)
        if state is None:
            raise InvalidProblem("warm_start: the given result carries no solver state")
        if state.key != built.key or np.size(state.w) != built.ocp.variables.size:
            raise InvalidProblem(f"warm_start: result of another NLP (m, J2 measure, terminal mode) = "
                                 f"{state.key}, "
                                 f"this request needs {built.key} (of this planner's robot)")
        return state

    def _arguments(self, built: _BuiltNlp, problem: PlanProblem) -> dict:
        lbx, ubx, lbg, ubg = self._bounds(built, problem)
        return {"p": self._parameters(built, problem), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}

    def _parameters(self, built: _BuiltNlp, problem: PlanProblem) -> np.ndarray:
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
        return built.ocp.parameters.pack(values, path, tangents)

    def _bounds(self, built: _BuiltNlp, problem: PlanProblem):
        """lbx, ubx (y(t_0) fixed, L >= 0) and lbg, ubg (BVP = 0, (9), (16) off at node 0, the
        reach rows bound at node m in CONSTRAINT mode and free elsewhere, (18) = 0)."""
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
            _reach_bounds(ocp, problem, last_lb, last_ub)
        rates = np.zeros(ocp.rate_rows.stop - ocp.rate_rows.start)
        lbg = np.concatenate([first_lb, np.tile(node_lb, m - 1), last_lb, rates])
        ubg = np.concatenate([first_ub, np.tile(node_ub, m - 1), last_ub, rates])
        return lbx, ubx, lbg, ubg

    def _terminals_and_reference(self, problem: PlanProblem, budget: "_Budget"):
        """(terminal configurations, y_FTL): the lazily searched IK solutions of CONSTRAINT mode
        (module docstring, Reach) and the request's y_FTL or, when the FTL deviation needs one
        and the request gives none, the derived one (Reference). The IK may use up to
        IK_TIME_SHARE of the request's time limit."""
        deadline = time.monotonic() + IK_TIME_SHARE * budget.remaining()
        aligned, reference = [], problem.reference_controls
        if (_needs_reference(problem) and problem.orientation_mode == OrientationMode.NONE
                and not beyond_reach(self.robot, problem.target_position)):
            # An FTL configuration has N + 1 free controls: it can reach a position (N = 3),
            # generically not a position and an orientation.
            aligned = list(itertools.islice(self._ik_search(problem, deadline, True), 1))
            reference = aligned[0].controls if aligned else None
        needs_general = problem.terminal_mode == TerminalMode.CONSTRAINT or reference is None
        search = self._ik_search(problem, deadline, False) if needs_general else None
        if _needs_reference(problem) and reference is None:
            aligned = list(itertools.islice(search, 1))
            source = aligned[0] if aligned else search.nearest
            reference = nearest_follow_the_leader(
                self.robot, problem.initial_controls if source is None else source.controls)
        return _Terminals(aligned, search), reference

    def _reach(self, built: _BuiltNlp, problem: PlanProblem, initial, state, terminals: "_Terminals",
               callback, budget) -> PlanResult:
        """CONSTRAINT mode: solve from the motions towards the IK solutions in turn (after a given
        warm start), at most MAX_REACH_ATTEMPTS solves of at most REACH_ITERATION_LIMIT
        iterations; a target no IK start reaches is UNREACHABLE, planned to the nearest reachable
        pose. See the module docstring, Reach."""
        failures, first = [], None
        for start in itertools.islice(itertools.chain([state] if state is not None else [],
                                                      terminals), MAX_REACH_ATTEMPTS):
            if isinstance(start, SolverState):
                start_point = start
            else:
                first = start.controls if first is None else first
                start_point = self._interpolated_start(built, problem, initial, start.controls)
            result = self._run(built, problem, start_point, callback, budget, REACH_ITERATION_LIMIT,
                               FALLBACK_RESERVE * budget.limit)
            if result.status in (PlanStatus.SUCCEEDED, PlanStatus.CANCELLED, PlanStatus.PREEMPTED):
                if failures:
                    result.message += f"; after {len(failures)} failed start(s): " + "; ".join(failures)
                return result
            failures.append(result.message)
            if result.status == PlanStatus.TIME_LIMIT:
                break
        if first is None and terminals.nearest is not None:
            return self._unreachable(built, problem, initial, terminals.nearest, callback, budget)
        if first is None:
            return PlanResult(PlanStatus.SOLVER_ERROR, "no terminal configuration: every inverse-"
                              "kinematics start failed" + "".join(f"; {f}" for f in failures),
                              request_id=problem.request_id, length_unit=problem.length_unit)
        fallback = self._interpolated_plan(built, problem, initial, first)
        fallback.message = ("no optimal plan (" + "; ".join(failures) + "): the plan is the "
                            "verified straight-line motion in the joints to the first IK solution, "
                            "feasible but not optimal")
        return fallback

    def _unreachable(self, built, problem, initial, nearest: IkSolution, callback, budget):
        """The target is outside the workspace (no IK start reaches it): plan to the nearest
        reachable pose in CONSTRAINT mode, report UNREACHABLE with its distance to the target."""
        retarget = dataclasses.replace(problem, target_position=nearest.tip_position,
                                       target_tangent=nearest.tip_tangent,
                                       target_quaternion=nearest.tip_quaternion)
        reachable = dataclasses.replace(nearest, position_error=0.0, orientation_error=0.0)
        result = self._reach(built, retarget, initial, None, _Terminals([reachable], None), callback,
                             budget)
        if not result.status.has_plan:
            return result
        result.tip_position_error = float(np.linalg.norm(result.final_tip_position
                                                         - problem.target_position))
        result.tip_tangent_error = _tangent_error(problem, result.backbones[-1].tip_tangent)
        result.status = PlanStatus.UNREACHABLE
        result.message = (f"target out of reach: the nearest reachable tip "
                          f"{np.round(nearest.tip_position, 6).tolist()} m is "
                          f"{1e3 * nearest.position_error:.3f} mm from r_tar"
                          + (f" and {np.degrees(nearest.orientation_error):.3f} deg from its "
                             "orientation" if nearest.orientation_error > 0 else "")
                          + f"; the plan ends there ({result.message})")
        return result

    def _interpolated_start(self, built: _BuiltNlp, problem: PlanProblem, initial, y_end) -> np.ndarray:
        """w of the motion y(t) = y(0) + t (y_end - y(0)) with the equilibria at the nodes
        (forward kinematics, each node warm-started from the previous one; the sweep's guess
        where it fails). y_end = y(0) is the constant start of penalty mode."""
        m, y0 = self.intervals, problem.initial_controls
        Y = y0[:, None] + (np.asarray(y_end, float) - y0)[:, None] * time_nodes(m)[None, :]
        X = [initial.X]
        if np.array_equal(y_end, y0):   # the constant start: every node is y(0)'s equilibrium
            return built.ocp.variables.pack(Y, np.zeros((y0.size, m)), X * (m + 1))
        for k in range(1, m + 1):
            try:
                X.append(self.model.solve(Y[:, k], X0=X[-1]).X)
            except KinematicsError:
                X.append(self.model.initial_guess(Y[:, k]))
        return built.ocp.variables.pack(Y, m * np.diff(Y, axis=1), X)

    def _interpolated_plan(self, built: _BuiltNlp, problem: PlanProblem, initial, y_end) -> PlanResult:
        """The straight-line motion to y_end as a verified plan (reach mode's last resort):
        SUCCEEDED if verified and within the tolerances, else SOLVER_ERROR."""
        w = self._interpolated_start(built, problem, initial, y_end)
        p = self._parameters(built, problem)
        stats = {"iter_count": 0, "return_status": "Solve_Succeeded"}
        result = self._result(built, problem, p, w, stats, 0.0)
        return self._classify(result, built.ocp.variables.unpack(w)[2], "Solve_Succeeded", None,
                              problem, 0.0)

    def _run(self, built: _BuiltNlp, problem: PlanProblem, start_point, callback,
             budget: "_Budget", iteration_limit: int | None = None, reserve: float = 0.0) -> PlanResult:
        """One IPOPT solve from ``start_point``: a SolverState (warm start) or a primal w;
        ``iteration_limit`` stops it earlier than IPOPT's max_iter (SOLVER_ERROR); it stops
        ``reserve`` seconds before the budget's deadline."""
        ocp = built.ocp
        arguments = self._arguments(built, problem)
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
        return self._classify(result, states, stats["return_status"], built.monitor.stop_status,
                              problem, budget.limit)

    def _result(self, built: _BuiltNlp, problem: PlanProblem, p, w, stats, solve_time) -> PlanResult:
        ocp = built.ocp
        J, M1, J1, J2, J3 = (float(v) for v in ocp.terms(w, p))
        if problem.path_positions is None:
            J1 = 0.0
        if problem.volume_measure == VolumeMeasure.FTL_DEVIATION and problem.reference_controls is None:
            J2 = float("nan")
        Y, V, _ = ocp.variables.unpack(w)
        # IPOPT relaxes bounds by ~1e-8 relative (bound_relax_factor): project L >= 0 (9) exactly.
        Y[:self.robot.n_tubes] = np.maximum(Y[:self.robot.n_tubes], 0.0)
        tip_r, tip_d3 = (np.asarray(v) for v in ocp.tips(w, p))
        return PlanResult(
            final_tip_position=tip_r[:, -1].copy(),
            status=PlanStatus.SOLVER_ERROR, message="", request_id=problem.request_id,
            objective=J, M1=M1, J1=J1, J2=J2, J3=J3,
            tip_position_error=float(np.linalg.norm(tip_r[:, -1] - problem.target_position)),
            tip_tangent_error=_tangent_error(problem, tip_d3[:, -1]),
            iterations=int(stats["iter_count"]), solve_time=solve_time,
            times=time_nodes(self.intervals), controls=Y.T.copy(), rates=V.T.copy(),
            length_unit=problem.length_unit, backbones=None)

    def _classify(self, result: PlanResult, states: list, return_status: str, stop_status, problem,
                  limit) -> PlanResult:
        if return_status == "User_Requested_Stop" and stop_status is not None:
            result.status = stop_status
            result.message = {PlanStatus.TIME_LIMIT: f"time limit of {limit:g} s reached; controls are "
                                                     "the last iterate, not a verified plan",
                              PlanStatus.CANCELLED: "stopped on request (cancelled)",
                              PlanStatus.SOLVER_ERROR: f"iteration limit of {REACH_ITERATION_LIMIT} "
                                                       "reached",
                              PlanStatus.PREEMPTED: "stopped on request (preempted)"}[stop_status]
            return result
        if return_status == "Maximum_WallTime_Exceeded":
            result.status, result.message = PlanStatus.TIME_LIMIT, "IPOPT max_wall_time reached"
            return result
        if return_status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            result.status, result.message = PlanStatus.SOLVER_ERROR, f"IPOPT: {return_status}"
            return result
        threshold = problem.stability_margin / 2 if problem.stability_guard else 0.0
        margins = [float(np.min(np.asarray(self._jacobi_dets(Xk, y)))) for y, Xk in zip(result.controls, states)]
        result.stability_margin = min(margins)
        low = [k for k in range(1, len(margins)) if not margins[k] >= threshold]
        if low:
            k = low[0]
            result.status = PlanStatus.UNSTABLE
            result.message = (f"unstable plan: the NLP state at t_{k} = {result.times[k]:.3f} has "
                              f"stability margin {margins[k]:.4g} < {threshold:g} "
                              f"({len(low)} node(s); IPOPT: {return_status})")
            return result
        try:
            result.backbones = self._verified_backbones(result, states)
        except KinematicsError as exc:
            result.status, result.message = PlanStatus.SOLVER_ERROR, f"verification failed: {exc}"
            return result
        failure, step_margin = self._continuation_check(result, threshold)
        result.stability_margin = min(result.stability_margin, step_margin)
        if failure:
            result.status = PlanStatus.UNSTABLE
            result.message = f"unstable plan: {failure} (IPOPT: {return_status})"
            return result
        miss = _terminal_miss(problem, result)
        if miss:
            result.status = PlanStatus.UNREACHABLE
            result.message = (f"target not reached: {miss}; this is the best reachable plan for "
                              f"these weights (IPOPT: {return_status})")
        else:
            result.status, result.message = PlanStatus.SUCCEEDED, f"IPOPT: {return_status}"
        return result

    def _continuation_check(self, result: PlanResult, threshold: float) -> tuple[str, float]:
        """Follow the piecewise-linear controls between the nodes with warm-started forward
        kinematics, ``continuation_substeps`` steps per interval (module docstring, Stability).
        Returns (why it fails or '', the minimum margin of the steps)."""
        lowest, Y, backbones, t = np.inf, result.controls, result.backbones, result.times
        for k in range(len(Y) - 1):
            try:
                followed = follow(self.model, backbones[k], Y[k + 1],
                                  steps=self.options.continuation_substeps)
            except KinematicsError as exc:
                return f"continuation from t_{k} did not converge ({exc})", lowest
            lowest = min(lowest, followed.lowest_margin)
            start, span = t[k], t[k + 1] - t[k]
            if followed.snaps:
                snap = followed.snaps[0]
                return (f"continuation step at t = {start + snap.fraction * span:.3f} leaves the "
                        f"stable branch (it ends at margin {snap.before.stability_margin:.3g}): "
                        f"the robot would snap, its tip by {snap.tip_jump:.3g} m"), lowest
            low = [j for j, margin in enumerate(followed.margins) if not margin >= threshold]
            if low:
                return (f"continuation step at t = {start + followed.fractions[low[0]] * span:.3f} "
                        f"has stability margin {followed.margins[low[0]]:.4g} < {threshold:g}"), lowest
            backbone = followed.backbone
            jump = float(np.abs(backbone.r - backbones[k + 1].r).max())
            if not jump <= self.options.continuation_tolerance:
                return (f"the continuation from t_{k} arrives {jump:.3g} m from the NLP state at "
                        f"t_{k + 1} (another branch: the robot would snap)"), lowest
        return "", lowest

    def _verified_backbones(self, result: PlanResult, states: list) -> list:
        """Forward kinematics at every node from the NLP state; raises KinematicsError on mismatch."""
        backbones = []
        for k, (y, Xk) in enumerate(zip(result.controls, states)):
            backbone = self.model.solve(y, X0=Xk)
            nlp_positions = np.asarray(self._backbone_positions(Xk, y)).T
            mismatch = float(np.abs(backbone.r - nlp_positions).max())
            if not mismatch <= self.options.verification_tolerance:
                raise KinematicsError(
                    f"at t_{k} = {result.times[k]:.3f} the NLP backbone is {mismatch:.3g} m from the "
                    f"forward-kinematics equilibrium (tolerance {self.options.verification_tolerance:g} m)")
            backbones.append(backbone)
        return backbones


def can_snap(robot: Robot) -> bool:
    """False only where the closed form proves a single (stable) equilibrium for every control
    within the length limits: one tube, or two tubes with c l_2,max^2 <= pi^2/4, c = kappa_1
    kappa_2 K11_1 K11_2 / (K11_1 + K11_2) (1/K33_1 + 1/K33_2) (model/stability.py, issue 16; exposed
    overlap l_2 = L_2 <= max_length_2). N >= 3: True (no closed form)."""
    n = robot.n_tubes
    if n == 1:
        return False
    if n >= 3:
        return True
    t1, t2 = robot.tubes
    kappa = [float(np.hypot(*t.precurvature[:2])) for t in (t1, t2)]
    c = (kappa[0] * kappa[1] * t1.K11 * t2.K11 / (t1.K11 + t2.K11) * (1 / t1.K33 + 1 / t2.K33))
    return bool(c * robot.max_lengths[1] ** 2 > np.pi ** 2 / 4)


class _Terminals:
    """The terminal configurations of one request: the given ones (the aligned FTL solution),
    then those of a lazy IK search (which runs only as far as they are taken); ``nearest`` is the
    search's nearest miss."""

    def __init__(self, given: list, search: IkSearch | None):
        self._given, self._search = given, search

    def __iter__(self):
        yield from self._given
        if self._search is not None:
            yield from self._search

    @property
    def nearest(self) -> IkSolution | None:
        return None if self._search is None else self._search.nearest


@dataclass
class _Budget:
    """A request's time limit [s] and its deadline (time.perf_counter())."""

    limit: float
    deadline: float

    def remaining(self) -> float:
        return max(self.deadline - time.perf_counter(), 0.0)


def _needs_reference(problem: PlanProblem) -> bool:
    """The FTL deviation (13) weighs in but the request gives no y_FTL: the planner derives it."""
    return (problem.volume_measure == VolumeMeasure.FTL_DEVIATION and problem.weights.lambda2 > 0
            and problem.reference_controls is None)


def _reach_bounds(ocp: TranscribedOcp, problem: PlanProblem, lb: np.ndarray, ub: np.ndarray) -> None:
    """Bounds of the reach rows at t_m (CONSTRAINT mode): |r - r_tar| <= tol' as |r - r_tar|^2 <=
    tol'^2 (in the objective unit), and d3 . n_tar >= cos(tol_angle') or (q . q_tar)^2 >=
    cos^2(tol_angle' / 2), each tolerance tightened by REACH_TIGHTENING."""
    tightening = 1 - REACH_TIGHTENING
    radius = tightening * problem.position_tolerance / problem.length_unit
    ub[ocp.rows["terminal_position"]] = radius ** 2
    angle = tightening * problem.orientation_tolerance
    mode = OrientationMode(problem.orientation_mode)
    if mode == OrientationMode.TANGENT:
        lb[ocp.rows["terminal_tangent"]] = np.cos(angle)
    if mode == OrientationMode.FULL:
        lb[ocp.rows["terminal_quaternion"]] = np.cos(angle / 2) ** 2


def _terminal_miss(problem: PlanProblem, result: PlanResult) -> str:
    """Why the plan's end misses the target ('' if it does not): the tip position beyond
    position_tolerance, and in CONSTRAINT mode the orientation beyond orientation_tolerance."""
    misses = []
    if not result.tip_position_error <= problem.position_tolerance:
        misses.append(f"the tip ends {1e3 * result.tip_position_error:.3f} mm from r_tar "
                      f"(tolerance {1e3 * problem.position_tolerance:.3f} mm)")
    if problem.terminal_mode == TerminalMode.CONSTRAINT:
        angle = orientation_error(problem.orientation_mode, result.backbones[-1],
                                  problem.target_tangent, problem.target_quaternion)
        if not angle <= problem.orientation_tolerance:
            misses.append(f"the tip orientation is {np.degrees(angle):.3f} deg off (tolerance "
                          f"{np.degrees(problem.orientation_tolerance):.3f} deg)")
    return " and ".join(misses)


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


def _tangent_error(problem: PlanProblem, tip_tangent) -> float:
    """Angle [rad] between d3(y(1), l_1) and the targeted tangent (0 without one)."""
    mode = OrientationMode(problem.orientation_mode)
    if mode == OrientationMode.TANGENT:
        return angle_between(tip_tangent, problem.target_tangent)
    if mode == OrientationMode.FULL:
        return angle_between(tip_tangent, np.asarray(directors(problem.target_quaternion)[2]).ravel())
    if problem.path_tangents is not None:
        return angle_between(tip_tangent, np.atleast_2d(problem.path_tangents)[-1])
    return 0.0
