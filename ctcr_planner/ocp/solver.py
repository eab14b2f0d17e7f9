"""The IPOPT side of the planner: options, the per-iteration monitor, the built solver instances.

One :class:`BuiltNlp` holds a transcribed NLP (17) with its cold- and warm-start IPOPT instances
(exact derivatives from ``TranscribedOcp.derivatives``) and the :class:`IterationMonitor`, IPOPT's
intermediate callback, which reports :class:`SolveProgress` and stops a solve on the request's time
limit, an iteration limit or the caller's answer. No ROS.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .nlp import TranscribedOcp
from .result import PlanStatus, SolveProgress

# IPOPT settings, chosen by measurement on the section 6 examples (bench/ocp.py, closing note).
# tol / constr_viol_tol: the BVP residuals are in m and rad, so the default constr_viol_tol of 1e-4
# would leave the robot visibly off its equilibrium; 1e-10 gives node states that the stand-alone
# forward kinematics reproduces to ~1e-10 m. mu_strategy adaptive: 12-15 iterations on 6.1 where
# the monotone (Fiacco-McCormick) rule needs 16-18, and up to 256 for lambda2 = 200.
# fixed_variable_treatment make_parameter_nodual: the fixed variables (y(t_0), fixed by its
# bounds (8), and with the stability guard the node-0 states, Planner._bounds) are taken out of
# the NLP as with IPOPT's default make_parameter, but without their bound multipliers, which cost
# one extra gradient evaluation per iteration (22 instead of 11 on the 6.1 plan); the iterates are
# the same to the last digit, and no caller uses those multipliers (a warm start reuses lam_x
# only for the same NLP, where these variables are fixed again).
IPOPT_OPTIONS = {
    "fixed_variable_treatment": "make_parameter_nodual",
    "tol": 1e-8,
    "constr_viol_tol": 1e-10,
    "acceptable_tol": 1e-6,
    "mu_strategy": "adaptive",
    "linear_solver": "mumps",
    "hessian_approximation": "exact",
    "print_level": 0,
    "sb": "yes",
}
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
    compiled: the per-node NLP blocks (values, gradient, Jacobian, Hessian; ``node_blocks.py``)
    compiled to C (True; CompilationError if not possible), in CasADi's VM (False, the default),
    or None: compiled if a C compiler is there, unless ``CTCR_COMPILED=0`` (as the forward
    kinematics' option, model/compiled.py). Off by default because a library, per tube count and
    NLP variant (any robot, any m), costs 8 s-2 min of compiler CPU on first use (then cached on
    disk); both paths give the same iterates to rounding.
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
    compiled: bool | None = False


class IterationMonitor(ca.Callback):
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


class BuiltNlp:
    """One transcribed NLP with its cold- and warm-start IPOPT instances and its monitor."""

    def __init__(self, ocp: TranscribedOcp, options: PlannerOptions, key: tuple):
        self.key = key
        self.ocp = ocp
        self.monitor = IterationMonitor(f"monitor_{id(self)}", self.ocp.variables.size,
                                         self.ocp.n_g, self.ocp.parameters.size)
        base = {**IPOPT_OPTIONS, "max_iter": options.max_iterations,
                "max_wall_time": options.max_wall_time, **options.ipopt}
        # calc_lam_p off: the multipliers of p are never used, and their computation would need
        # derivatives of the compiled node values (``node_blocks``), which have none.
        common = {**self.ocp.derivatives, "print_time": False, "iteration_callback": self.monitor,
                  "calc_lam_p": False}
        self.cold = ca.nlpsol("ocp_cold", "ipopt", self.ocp.nlp,
                              {**common, "ipopt": base})
        self.warm = ca.nlpsol("ocp_warm", "ipopt", self.ocp.nlp,
                              {**common, "ipopt": {**base, **IPOPT_WARM_START_OPTIONS}})


@dataclass
class Budget:
    """A request's time limit [s] and its deadline (time.perf_counter())."""

    limit: float
    deadline: float

    def remaining(self) -> float:
        return max(self.deadline - time.perf_counter(), 0.0)
