"""Direct transcription of the optimal control problem (17) into one sparse NLP (section 5).

Decision variables w = [vec(Z), vec(V)]:

* Z (nz x (m+1)), column k is the stage z_k = [y(t_k); vec(X_k)]: the controls and the
  discretised BVP state X_k (nx x n_nodes) of the robot at node t_k. The BVP (6)-(7) holds at every
  node as equality constraints ``model.residual(X_k, y_k, p) = 0``: no forward-kinematics problem
  is solved inside the optimisation. y(t_0) is fixed to y(0) by its bounds (eq. 8).
* V (2N x m): the rates v_{k+1/2}, tied to Y by the central differences (18).

Constraints g = [per node k = 0..m: BVP residual, tube lengths l(t_k) (9), tip-tangent cone
d3 . axis (16), the three reach rows of the terminal constraint (``node_row_sizes``); then the
central differences (18)]. L_k >= 0 of (9) are variable bounds; the bounds of the length, cone and
reach rows are set per solve (node 0 is fixed, its rows are free; the reach rows bind at t_m in
CONSTRAINT mode only), so one built NLP serves problems with and without the cone and both
terminal modes.

Objective (section 5): J = sum_k f_node(z_k) + sum_k f_interval(z_k, z_{k+1}, v_k) with
f_node = lambda0 [k = m] M1 + w_k (lambda1 J1-integrand + lambda2 J2-inner (13)) (trapezoid weights
w_k) and f_interval = lambda2 swept area (15) + lambda3 (1/m) |v_k|^2 (J3).

Derivatives: every node and interval quantity is one SX Function whose gradient, Jacobian and
Lagrangian Hessian are generated symbolically once (CasADi AD) and mapped over the nodes and
intervals; with ``compiled`` the node's four blocks are instead the compiled chain-rule blocks
of ``node_blocks.py`` (same values to rounding, ``TranscribedOcp.evaluation`` says which). The
stage functions are CSE'd (``ca.cse``), their Hessians are not: CSE of a Hessian
removes only 2-5 % of its instructions (198k -> 189k per node), does not change the solve times
measurably, and cost 0.57 s of a 0.79 s build (FTL deviation) and 3.5 s of 4.0 s (swept area;
bench/ocp.py). :class:`TranscribedOcp` assembles the blocks into the NLP's block (tri)diagonal
Jacobian and Hessian and hands them to ``nlpsol`` as ``grad_f``, ``jac_g`` and ``hess_lag``. The
symbolic work is therefore independent of m (only the sparse MX assembly grows with m), and
evaluation is one pass of SX code per block. bench/ocp.py compares this with CasADi's own MX AD
(about 2x slower solves) and with expanding the whole NLP to SX (slightly faster solves, but a
build growing with m).

Every request datum that is not a bound is a parameter (:class:`ParameterLayout`), the FTL
reference y_FTL of (13) included: the closed-form curve (13)-(14) is an expression of symbolic
controls (``FollowTheLeaderCurve``), so one built NLP per (m, J2 measure) serves any reference. The
parameter value must be an FTL configuration; ``validate_problem`` checks it before a solve.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from ctcr_planner.model import FollowTheLeaderCurve, KinematicsModel

from . import node_blocks
from . import objectives as obj
from .clearance import ClearanceSpec, point_count
from .grid import trapezoid_weights
from .layout import ParameterLayout, VariableLayout
from .problem import VolumeMeasure

# Smoothing of the norm in (15) (note 12), in the objective's length unit squared: the area density
# vanishes at the base. The distance of (13) is smoothed by the request's ``distance_smoothing``
# (an NLP parameter; PlanProblem's docstring says how it was chosen).
AREA_SMOOTHING = 1e-6
# The stability rows' curvature mu_j d2 det G_j / dz2 (third derivatives of the torsion RK4
# steps, two thirds of a node's Hessian) is left out of the Hessian of the Lagrangian
# lam_f f + lam_g . g at a node whose stability multipliers are all at most this times |lam_f|
# (TranscribedOcp._node_hessians): relative to the objective's factor, so that a scaling of the
# objective (IPOPT's, the weights, the length unit), which scales the multipliers with it, does
# not move the switch; lam_f = 0 (IPOPT's restoration phase) keeps the curvature. The
# KKT conditions, hence the solution, do not depend on the Hessian; an inactive row's multiplier
# goes to 0 with IPOPT's barrier parameter, so near the solution the Hessian is exact where it
# matters and Newton's local convergence is kept; a binding stability row keeps its curvature.
# Measured (bench/curvature_floor.py) on 17 guard-binding high_curvature requests (deltas
# 0.01-0.4, turning and seeded random ones): floors of 1e-4 and 1e-2 give the exact Hessian's
# statuses and J (to 1.4e-14 and 3.5e-12), 516 and 517 iterations in all against 516; leaving
# the curvature out always makes 8 of them UNSTABLE or end far off (797 iterations). The 6.1
# plan: the same 9 and 4 iterations and J, CPU 40.7 against 45.7 ms cold and 20.7 against
# 25.8 ms warm (compiled, one process; 1e-3 and 1e-2 the same within the noise).
STABILITY_CURVATURE_FLOOR = 1e-4


class TranscribedOcp:
    """The NLP of (17) for one robot model, m intervals and a J2 measure (any FTL reference);
    with ``terminal_constraint`` its node blocks also have the reach rows of CONSTRAINT mode
    (``node_row_sizes``; a separate NLP, so that penalty-mode solves are those without the rows);
    with ``stability_rows`` (N >= 2) they also have the margin rows det G(s_j) of issue 16 at the
    samples of the segments with >= 2 tubes (``n_stability_rows``; again a separate NLP); with
    ``clearance`` (a ClearanceSpec) they also have one obstacle-clearance row per backbone point
    (issue 21, ``clearance.py``; the obstacles are parameters, one NLP per spec).

    ``compiled``: the evaluation mode of ``model.compiled.requested`` for the node blocks.

    Attributes: ``nlp`` (dict x, p, f, g), ``blocks`` and ``evaluation`` (the node blocks and
    how they are evaluated), ``derivatives`` (dict of nlpsol options grad_f, jac_g,
    hess_lag), ``variables``, ``parameters``, ``rows`` (slices of g per node block and for the
    rates), ``report`` Function (w, p) -> (J, M1, J1, J2, J3, tip positions and tangents
    (3 x (m+1) each)), one evaluation of the node Functions for all.
    """

    def __init__(self, model: KinematicsModel, intervals: int, volume_measure: VolumeMeasure,
                 terminal_constraint: bool = False, stability_rows: bool = False,
                 clearance: ClearanceSpec | None = None, compiled: str = "interpreted"):
        self.model = model
        self.clearance = clearance
        self.intervals = m = intervals
        self.volume_measure = VolumeMeasure(volume_measure)
        self.terminal_constraint = bool(terminal_constraint)
        self.stability_rows = bool(stability_rows) and model.n_tubes >= 2
        n = model.n_tubes
        self.variables = V_ = VariableLayout(2 * n, model.nx, model.n_nodes, m)
        self.parameters = ParameterLayout(m, n, clearance.n_parameters if clearance else 0)
        self.max_tube_lengths = model.robot.length_bounds()[1][n:]

        node = self._node_function()
        self.blocks, self.evaluation = node_blocks.evaluated_blocks(self, node, compiled)
        interval = self._interval_function()
        # Issue 21: the clearance rows end each node's block; their own Functions (rows, Jacobian,
        # Hessian by the chain rule through the backbone points, clearance.py).
        self._clearance = (clearance.node_functions(
            model, V_.nz, self.parameters.n_global,
            ParameterLayout._slices(self.parameters.global_sizes)["obstacles"])
            if clearance is not None else None)
        self.n_node_rows = sum(size for _, size in self.node_row_sizes())
        self.rows = self.node_rows()
        self.n_g = self.n_node_rows * (m + 1) + 2 * n * m
        self.rate_rows = slice(self.n_node_rows * (m + 1), self.n_g)

        w = ca.MX.sym("w", V_.size)
        p = ca.MX.sym("p", self.parameters.size)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self.n_g)
        Z, V = V_.split(w)
        p_global, p_nodes = self.parameters.split(p)
        node_weights = ca.DM(np.vstack([trapezoid_weights(m), np.eye(1, m + 1, m)]))  # w_k, [k = m]
        p_request = p_global[:self.parameters.n_request]   # all but the obstacles
        node_args = [Z, p_nodes, node_weights, p_request]
        interval_args = [Z[:, :-1], Z[:, 1:], V, p_request]
        self._clearance_args = [Z, p_global]

        f_nodes, g_nodes = self.blocks.values.map(m + 1)(*node_args)
        f_report, _, *report = node.map(m + 1)(*node_args)
        if self._clearance is not None:
            g_nodes = ca.vertcat(g_nodes, self._clearance[0].map(m + 1)(*self._clearance_args))
        f_intervals, *interval_report = interval.map(m)(*interval_args)
        rate_jacobian = self._rate_jacobian()
        rates = ca.mtimes(rate_jacobian, w)
        g = ca.vertcat(ca.vec(g_nodes), rates)
        f = ca.sum2(f_nodes) + ca.sum2(f_intervals)
        self.nlp = {"x": w, "p": p, "f": f, "g": g}

        f_from_gradient, grad = self._gradient(interval, node_args, interval_args, f_intervals)
        g_from_jacobian, jac = self._jacobian(node_args, rate_jacobian, rates)
        mu_nodes = ca.reshape(lam_g[:self.n_node_rows * (m + 1)], self.n_node_rows, m + 1)
        hess = self._hessian(interval, node_args, interval_args, lam_f, mu_nodes)
        self.derivatives = {
            "grad_f": ca.Function("nlp_grad_f", [w, p], [f_from_gradient, grad], ["x", "p"],
                                  ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [w, p], [g_from_jacobian, jac], ["x", "p"],
                                 ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [ca.triu(hess)],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        }

        M1, J1, deviation, tip_r, tip_d3 = report
        swept, J3 = interval_report
        J2 = (ca.sum2(deviation) if self.volume_measure == VolumeMeasure.FTL_DEVIATION
              else ca.sum2(swept))
        self.report = ca.Function(
            "ocp_report", [w, p],
            [ca.sum2(f_report) + ca.sum2(f_intervals), M1[-1], ca.sum2(J1), J2, ca.sum2(J3), tip_r,
             tip_d3],
            ["w", "p"], ["J", "M1", "J1", "J2", "J3", "r", "d3"])

    def node_row_sizes(self) -> list:
        """(name, size) of the constraint rows of one node, in order: the BVP residual, the tube
        lengths l_k (9), the tip-tangent cone d3 . axis (16), and the reach rows of the terminal
        constraint if the NLP has them (bound at t_m only): |r_tip - r_tar|^2 in unit^2 and the
        two ``objectives.orientation_cosines``."""
        model = self.model
        rows = [("residual", model.nx * model.n_nodes), ("lengths", model.n_tubes), ("cone", 1)]
        if self.terminal_constraint:
            rows += [("terminal_position", 1), ("terminal_tangent", 1), ("terminal_quaternion", 1)]
        if self.stability_rows:
            rows += [("stability", self.n_stability_rows)]
        if self.clearance is not None:
            rows += [("clearance", point_count(model.n_samples))]
        return rows

    def node_rows(self) -> dict:
        """{name: slice} of :meth:`node_row_sizes` in one node's rows."""
        offsets = np.cumsum([0] + [size for _, size in self.node_row_sizes()])
        return {name: slice(int(a), int(b))
                for (name, _), a, b in zip(self.node_row_sizes(), offsets[:-1], offsets[1:])}

    @property
    def n_stability_rows(self) -> int:
        """Backbone samples of the segments S_N..S_2 (>= 2 tubes), base first: det G(s_j) there.
        Beyond the end of tube 2 only tube 1 is present and det G = 1 identically (no rows)."""
        model = self.model
        return (model.n_tubes - 1) * model.intervals_per_segment * model.substeps

    # ---- stage functions (SX) --------------------------------------------------------------------

    def node_symbols(self) -> list:
        """SX symbols of a node's inputs: z_k, node parameters, (w_k, [k = m]), global parameters."""
        return [ca.SX.sym("z", self.variables.nz), ca.SX.sym("p_node", self.parameters.n_node),
                ca.SX.sym("node_weight", 2), ca.SX.sym("p_global", self.parameters.n_request)]

    def _node_function(self) -> ca.Function:
        """One time node t_k: (z_k, node parameters, (w_k, [k = m]), global parameters) ->
        (f_node, g_node, M1, w_k J1-integrand, w_k J2-inner, tip position, tip tangent)."""
        model, n = self.model, self.model.n_tubes
        z, p_node, node_weight, p_global = inputs = self.node_symbols()
        y, X = z[:2 * n], ca.reshape(z[2 * n:], model.nx, model.n_nodes)
        S = model.sample_expressions(X, y)
        dets = model.jacobi_determinant_expressions(X, y) if self.stability_rows else None
        outputs = self.node_outputs(y, X, S, dets, p_node, node_weight, p_global)
        return ca.Function("ocp_node", inputs, ca.cse(outputs))

    def node_outputs(self, y, X, S, dets, p_node, node_weight, p_global, params=None) -> list:
        """[f_node, g_node, M1, w_k J1-integrand, w_k J2-inner, tip position, tip tangent] of one
        node from its controls y, nodes X, the states S at the samples
        (``KinematicsModel.sample_expressions``) and det G at the samples (stability rows);
        ``params``: the tubes' parameter vector (symbolic: any robot with these N tubes), else the
        model's robot."""
        model, n = self.model, self.model.n_tubes
        G = self.parameters.split_global(p_global)
        P = self.parameters.split_node(p_node)
        unit = G["unit"]
        backbone = model.backbone_from_samples(S, X, y)
        tip_r, tip_q, tip_d3 = backbone["tip_position"], backbone["tip_quaternion"], backbone["tip_tangent"]
        M1 = obj.final_penalty(tip_r, tip_q, tip_d3, G["target_position"], G["target_quaternion"],
                               G["target_tangent"], G["quaternion_weight"], G["tangent_weight"], unit)
        J1 = node_weight[0] * obj.path_tracking_integrand(
            tip_r, tip_d3, P["path_position"], P["path_tangent"], G["path_orientation_weight"], unit)
        if self.volume_measure == VolumeMeasure.FTL_DEVIATION:
            reference_curve = FollowTheLeaderCurve(model.robot, G["reference_controls"],
                                                   params=params)
            reference = reference_curve.position(backbone["s"])
            J2 = node_weight[0] * obj.ftl_deviation_inner(backbone["s"], backbone["r"], reference,
                                                          unit, G["distance_smoothing"])
        else:
            J2 = 0 * y[0]
        lam = G["weights"]
        f = node_weight[1] * lam[0] * M1 + lam[1] * J1 + lam[2] * J2
        A = model.robot.length_bounds()[0][n:]
        g = [model.residual_from_samples(X, y, S), ca.mtimes(ca.DM(A), y[:n]),
             obj.tangent_cone_margin(tip_d3, G["cone_axis"])]
        if self.terminal_constraint:
            g += [obj.position_penalty(tip_r, G["target_position"], unit),
                  *obj.orientation_cosines(tip_q, tip_d3, G["target_tangent"], G["target_quaternion"])]
        if self.stability_rows:
            # Issue 16: det G(s_j) of the Jacobi criterion (model/stability.py) at the samples of
            # S_N..S_2, bound >= delta at t_1..t_m (Planner._bounds); exact derivatives by AD.
            g.append(ca.vec(dets[:, :self.n_stability_rows]))
        return [f, ca.vertcat(*g), M1, J1, J2, tip_r, tip_d3]

    def _interval_function(self) -> ca.Function:
        """One interval [t_k, t_{k+1}]: (z_k, z_{k+1}, v_{k+1/2}, global parameters) ->
        (f_interval, swept area (15), J3 part)."""
        model, n, m = self.model, self.model.n_tubes, self.intervals
        nz = self.variables.nz
        za, zb = ca.SX.sym("z_a", nz), ca.SX.sym("z_b", nz)
        v = ca.SX.sym("v", 2 * n)
        p_global = ca.SX.sym("p_global", self.parameters.n_request)
        G = self.parameters.split_global(p_global)
        unit, lam = G["unit"], G["weights"]
        J3 = obj.rate_regularisation(v, n, m, unit)
        if self.volume_measure == VolumeMeasure.SWEPT_AREA:
            ra, rb = (model.backbone_expressions(ca.reshape(z_[2 * n:], model.nx, model.n_nodes),
                                                 z_[:2 * n], model.params)["r"] for z_ in (za, zb))
            swept = obj.swept_area_between(ra, rb, unit, AREA_SMOOTHING)
        else:
            swept = ca.SX(0)
        f = lam[2] * swept + lam[3] * J3
        outputs = ca.cse([f, swept, J3])
        return ca.Function("ocp_interval", [za, zb, v, p_global], outputs)

    # ---- assembly of the derivatives ---------------------------------------------------------------

    def _rate_jacobian(self) -> ca.DM:
        """Constant Jacobian of the central differences (18): v_k - m (y_{k+1} - y_k) = 0."""
        L, m = self.variables, self.intervals
        nc = L.n_controls
        rows, cols, vals = [], [], []
        for k in range(m):
            for i in range(nc):
                row = k * nc + i
                rows += [row, row, row]
                cols += [L.n_z + k * nc + i, (k + 1) * L.nz + i, k * L.nz + i]
                vals += [1.0, -m, m]
        return ca.DM.triplet(rows, cols, ca.DM(vals), m * nc, L.size)

    def _gradient(self, interval, node_args, interval_args, f_intervals):
        """(f, grad f): node gradients on z_k, interval gradients added to z_k, z_{k+1} and v_k;
        f from the node gradient blocks (their values) and the intervals' ``f_intervals``."""
        nz, m = self.variables.nz, self.intervals
        za, zb, v = interval.sx_in(0), interval.sx_in(1), interval.sx_in(2)
        f_int = interval(*interval.sx_in())[0]
        interval_grad = ca.Function("ocp_interval_grad", interval.sx_in(),
                                    [ca.gradient(f_int, za), ca.gradient(f_int, zb), ca.gradient(f_int, v)])
        f_nodes, G = self.blocks.gradient.map(m + 1)(*node_args)
        Ga, Gb, Gv = interval_grad.map(m)(*interval_args)
        zero = ca.MX(nz, 1)
        G = G + ca.horzcat(Ga, zero) + ca.horzcat(zero, Gb)
        return ca.sum2(f_nodes) + ca.sum2(f_intervals), ca.vertcat(ca.vec(G), ca.vec(Gv))

    def _jacobian(self, node_args, rate_jacobian, rates):
        """(g, Jacobian of g): block diagonal over the nodes, then the constant rate rows; g from
        the node and clearance Jacobian Functions (their values) and the ``rates`` rows."""
        m, L = self.intervals, self.variables
        g_nodes, J = self.blocks.jacobian.map(m + 1)(*node_args)
        blocks = ca.horzsplit(J, L.nz)
        if self._clearance is not None:
            rows, clearance_jacobian = self._clearance[1].map(m + 1)(*self._clearance_args)
            g_nodes = ca.vertcat(g_nodes, rows)
            blocks = [ca.vertcat(block, row)
                      for block, row in zip(blocks, ca.horzsplit(clearance_jacobian, L.nz))]
        node_rows = ca.horzcat(ca.diagcat(*blocks), ca.MX(self.n_node_rows * (m + 1), L.size - L.n_z))
        return ca.vertcat(ca.vec(g_nodes), rates), ca.vertcat(node_rows, rate_jacobian)

    def _node_hessians(self, node_args, lam_f, mu_nodes):
        """The node Hessian blocks side by side; with stability rows, a node whose stability
        multipliers are all at most STABILITY_CURVATURE_FLOOR |lam_f| in magnitude gets the
        partial Hessian (``NodeBlocks.partial_hessian``, evaluated alone: a short-circuit
        switch)."""
        blocks, m = self.blocks, self.intervals
        if blocks.partial_hessian is None:
            return blocks.hessian.map(m + 1)(*node_args, lam_f, mu_nodes)
        switch = ca.Function.conditional("ocp_node_hess_switch", [blocks.partial_hessian],
                                         blocks.hessian)
        stability = mu_nodes[self.rows["stability"], :]
        floor = STABILITY_CURVATURE_FLOOR * ca.fabs(lam_f)
        curved = ca.horzcat(*[ca.norm_inf(stability[:, k]) > floor for k in range(m + 1)])
        return switch.map(m + 1)(curved, *node_args, lam_f, mu_nodes)

    def _hessian(self, interval, node_args, interval_args, lam_f, mu_nodes):
        """Hessian of the Lagrangian lam_f f + lam_g . g: block tridiagonal in the stages (the
        intervals couple z_k and z_{k+1}), block diagonal in v; the rate rows are linear."""
        m, L = self.intervals, self.variables
        nz = L.nz
        own = self.blocks.values.size1_out(1)   # the node function's rows; then the clearance rows
        sigma = ca.SX.sym("sigma")
        u = ca.vertcat(*interval.sx_in()[:3])
        f_int = interval(*interval.sx_in())[0]
        H_int = ca.hessian(sigma * f_int, u)[0]
        parts = ca.Function("ocp_interval_hess", interval.sx_in() + [sigma],
                            [H_int[:nz, :nz], H_int[:nz, nz:2 * nz], H_int[nz:2 * nz, nz:2 * nz],
                             H_int[2 * nz:, 2 * nz:]])
        Hn = ca.horzsplit(self._node_hessians(node_args, lam_f, mu_nodes[:own, :]), nz)
        if self._clearance is not None:
            Hc = ca.horzsplit(self._clearance[2].map(m + 1)(*self._clearance_args,
                                                            mu_nodes[own:, :]), nz)
            Hn = [a + b for a, b in zip(Hn, Hc)]
        Haa, Hab, Hbb, Hvv = (ca.horzsplit(H, H.size1())
                              for H in parts.map(m)(*interval_args, lam_f))
        zero = ca.MX(nz, nz)
        rows = []
        for k in range(m + 1):
            diagonal = Hn[k] + (Haa[k] if k < m else 0) + (Hbb[k - 1] if k > 0 else 0)
            rows.append(ca.horzcat(*([zero] * k), diagonal, *([Hab[k]] if k < m else []),
                                   *([zero] * max(0, m - k - 1))))
        H_z = ca.vertcat(*rows)
        return ca.diagcat(H_z, ca.diagcat(*Hvv))


def shared_transcription(model: KinematicsModel, intervals: int, volume_measure: VolumeMeasure,
                         terminal_constraint: bool = False, stability_rows: bool = False,
                         clearance: ClearanceSpec | None = None,
                         compiled: str = "interpreted") -> TranscribedOcp:
    """The process's one :class:`TranscribedOcp` of ``model`` (by identity: take it from
    ``shared_model``), m = ``intervals``, the J2 measure, the terminal rows and the clearance
    spec and the evaluation mode of its node blocks, built on first use; at most 4 are kept
    (each holds tens of MB of CasADi Functions),
    least recently used dropped.

    A transcription is never modified after construction: the IPOPT instances built on it (one
    set per :class:`~ctcr_planner.ocp.planner.Planner`) only evaluate its Functions, which CasADi
    allows from several threads at once (see ``shared_model``).
    """
    return _cached_transcription(model, int(intervals), VolumeMeasure(volume_measure),
                                 bool(terminal_constraint), bool(stability_rows), clearance,
                                 compiled)


@functools.lru_cache(maxsize=4)
def _cached_transcription(model: KinematicsModel, intervals: int, volume_measure: VolumeMeasure,
                          terminal_constraint: bool, stability_rows: bool = False,
                          clearance: ClearanceSpec | None = None,
                          compiled: str = "interpreted") -> TranscribedOcp:
    """The cache behind :func:`shared_transcription`, keyed by normalised arguments."""
    return TranscribedOcp(model, intervals, volume_measure, terminal_constraint, stability_rows,
                          clearance, compiled)
