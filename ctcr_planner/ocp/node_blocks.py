"""The per-node blocks of the NLP (17): values (f_k, g_k), grad f_k, d g_k / dz_k and the Hessian
of sigma f_k + mu . g_k, in two forms with the same values (to rounding).

* ``sx_blocks``: one SX Function each, CasADi's AD of the whole node (every RK4 step inlined):
  the fastest form in CasADi's VM, but too big to compile (6.1 problem, Table 1 robot: a Hessian
  of 226k instructions, 5.2 MB of C, 89 s of ``cc -O1``).
* ``chain_blocks``: MX Functions that call one SX Function per RK4 step, Jacobi back step
  (stability rows) and the node's objective and rows, with exact derivatives by the chain rule
  (``chain.py``): generated C holds each stage and its derivatives once (``evaluated_blocks``).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import casadi as ca

from ctcr_planner.model import compiled
from ctcr_planner.model import equations as eq
from ctcr_planner.model import stability
from ctcr_planner.model.shooting import ShootingGrid

from .chain import Chain, stage_jacobian


@dataclass(frozen=True)
class NodeBlocks:
    """Functions of one node (z_k, p_node, node_weight, p_global): ``values`` -> (f_k, g_k),
    ``gradient`` -> (f_k, grad f_k (nz)), ``jacobian`` -> (g_k, d g_k / dz_k), ``hessian``
    (.., sigma, mu) -> d2 (sigma f_k + mu . g_k) / dz_k2; with stability rows also
    ``partial_hessian``, the same without the stability rows' curvature (their mu taken as 0: no
    third derivatives of the torsion steps; about a third of the full Hessian's CPU per call for
    the Table 1 robot; ``TranscribedOcp._node_hessians`` uses it where those multipliers are
    negligible). The derivative blocks return their
    values as well: nlpsol's grad_f and jac_g Functions return f and g beside the derivatives
    (IPOPT takes its f and g from nlp_f and nlp_g), and CasADi's VM evaluates every output, so
    taken from the derivative blocks they cost no extra pass of the values map per call."""

    values: ca.Function
    gradient: ca.Function
    jacobian: ca.Function
    hessian: ca.Function
    partial_hessian: ca.Function | None = None

    def functions(self) -> tuple:
        return tuple(getattr(self, field.name) for field in dataclasses.fields(self)
                     if getattr(self, field.name) is not None)

    def replaced(self, function_of) -> "NodeBlocks":
        """The blocks with each Function f replaced by ``function_of(f)`` (field by field)."""
        return dataclasses.replace(self, **{
            field.name: function_of(getattr(self, field.name)) for field in dataclasses.fields(self)
            if getattr(self, field.name) is not None})


def without_rows(mu, rows: slice | None):
    """``mu`` (SX or MX) with structural zeros at ``rows`` (None: unchanged)."""
    if rows is None:
        return mu
    return ca.vertcat(mu[:rows.start], type(mu)(rows.stop - rows.start, 1), mu[rows.stop:])


def sx_blocks(node: ca.Function, stability: slice | None = None) -> NodeBlocks:
    """The blocks of the SX node Function ``TranscribedOcp._node_function``, by CasADi's AD;
    ``stability``: the node's stability rows (a partial Hessian without them) or None."""
    inputs = node.sx_in()
    z = inputs[0]
    f, g = node(*inputs)[:2]
    sigma, mu = ca.SX.sym("sigma"), ca.SX.sym("mu", g.numel())

    def hessian(label, multipliers):
        return ca.Function(label, inputs + [sigma, mu],
                           [ca.hessian(sigma * f + ca.dot(multipliers, g), z)[0]])
    return NodeBlocks(
        ca.Function("ocp_node_values", inputs, [f, g]),
        ca.Function("ocp_node_grad", inputs, [f, ca.gradient(f, z)]),
        ca.Function("ocp_node_jac", inputs, [g, ca.jacobian(g, z)]),
        hessian("ocp_node_hess", mu),
        hessian("ocp_node_partial_hess", without_rows(mu, stability)) if stability else None)


@functools.cache
def step_stage(n_tubes: int, k: int, steps_per_segment: int) -> ca.Function:
    """(x, L_k, p) -> x after one RK4 step of length L_k / steps in S_k (``ShootingGrid``)."""
    step = ShootingGrid(n_tubes, 1, steps_per_segment).rk4_step(k)
    x, L = ca.SX.sym("x", eq.state_size(n_tubes)), ca.SX.sym("L")
    p = ca.SX.sym("p", eq.param_size(n_tubes))
    return ca.Function(f"ocp_step_S{k}", [x, L, p], [step(x, L / steps_per_segment, p)])


@functools.cache
def tangent_stage(n_tubes: int, k: int, steps_per_segment: int) -> ca.Function:
    """(z, L_k, p) -> vec M: the tangent map M = dPhi/dz of a torsion RK4 step of S_k with
    h = L_k / steps (``stability.rk4_step_jacobian``)."""
    tangent = stability.rk4_step_jacobian(n_tubes, k)
    z, h, p = tangent.sx_in()
    L = ca.SX.sym("L")
    return ca.Function(f"ocp_tangent_S{k}", [z, L, p], [ca.vec(tangent(z, L / steps_per_segment, p))])


@functools.cache
def back_stage(n_tubes: int) -> ca.Function:
    """(vec M, vec W_{j+1}) -> (vec W_j, det G_j): the Jacobi back step W_j = M^-1 W_{j+1}
    (``stability.jacobi_back_step``) from the tangent map M of :func:`tangent_stage`."""
    nz, nb = stability.torsion_size(n_tubes), n_tubes - 1
    M, W = ca.SX.sym("M", nz * nz), ca.SX.sym("W", nz * nb)
    W_next, det = stability.jacobi_back_step(
        lambda *_: ca.reshape(M, nz, nz), None, None, None, ca.reshape(W, nz, nb))
    return ca.Function(f"ocp_back_N{n_tubes}", [M, W], [ca.vec(W_next), det])


@functools.cache
def back_stage_derivatives(n_tubes: int) -> tuple:
    """(jacobian, hessian) of :func:`back_stage` for ``Chain.call``: CasADi's AD but the
    Hessian of l = lambda_W . V + lambda_d det V_top, V = M^-1 W, in closed form (4.7k instead of
    17.4k instructions for N = 3, 38k instead of 124k for N = 4): with dV = M^-1 (dW - dM V) and
    d2V = -2 M^-1 dM dV, d2l = G : d2V + lambda_d d2det(V_top)[dV_top, dV_top], G = dl/dV."""
    back = back_stage(n_tubes)
    jacobian = stage_jacobian(back, 2)
    nz, nb = stability.torsion_size(n_tubes), n_tubes - 1
    M, W = back.sx_in()
    lambda_W, lambda_d = ca.SX.sym("lambda0", nz * nb), ca.SX.sym("lambda1")
    M, W = ca.reshape(M, nz, nz), ca.reshape(W, nz, nb)
    V = ca.solve(M, W)
    top = ca.SX.sym("V_top", nb * nb)
    det = ca.det(ca.reshape(top, nb, nb))
    at_V = [ca.vec(V[:nb, :])]
    det_gradient = ca.substitute([ca.gradient(det, top)], [top], at_V)[0]
    det_hessian = ca.substitute([ca.hessian(det, top)[0]], [top], at_V)[0]
    G = ca.reshape(lambda_W, nz, nb) + lambda_d * ca.vertcat(ca.reshape(det_gradient, nb, nb),
                                                              ca.SX(nz - nb, nb))
    dM, dW = ca.SX.sym("dM", nz, nz), ca.SX.sym("dW", nz, nb)
    dV = ca.solve(M, dW - ca.mtimes(dM, V))
    d2V = -2 * ca.solve(M, ca.mtimes(dM, dV))
    dV_top = ca.vec(dV[:nb, :])
    second = ca.dot(ca.vec(G), ca.vec(d2V)) + lambda_d * ca.mtimes([dV_top.T, det_hessian, dV_top])
    H = ca.hessian(second / 2, ca.vertcat(ca.vec(dM), ca.vec(dW)))[0]
    hessian = ca.Function(f"{back.name()}_hess", [*back.sx_in(), lambda_W, lambda_d], [H])
    return jacobian, hessian


def leaf_stage(ocp) -> ca.Function:
    """(y, vec X, vec S, det G at the samples, p_node, node_weight, p_global, p) -> (f_k, g_k):
    the node's objective and rows from the states at its samples (``TranscribedOcp.node_outputs``)
    for the tubes' parameters p."""
    model, n = ocp.model, ocp.model.n_tubes
    params = ca.SX.sym("p", eq.param_size(n))
    y = ca.SX.sym("y", 2 * n)
    X = ca.SX.sym("X", model.nx * model.n_nodes)
    S = ca.SX.sym("S", model.nx * model.n_samples)
    dets = ca.SX.sym("dets", model.n_samples if ocp.stability_rows else 0)
    _, p_node, node_weight, p_global = ocp.node_symbols()
    f, g = ocp.node_outputs(y, ca.reshape(X, model.nx, model.n_nodes),
                            ca.reshape(S, model.nx, model.n_samples), dets.T, p_node,
                            node_weight, p_global, params)[:2]
    return ca.Function("ocp_leaf", [y, X, S, dets, p_node, node_weight, p_global, params], [f, g])


def chain_blocks(ocp, name: str) -> NodeBlocks:
    """The blocks as MX Functions of stage calls (module docstring), named ``<name>_values`` etc.,
    with the tubes' parameter vector p (``equations.param_size``) as their last input: the same
    Functions for every robot with the model's N tubes and discretisation (:func:`bound`)."""
    model, n = ocp.model, ocp.model.n_tubes
    grid, nx = model.grid, model.nx
    z = ca.MX.sym("z", ocp.variables.nz)
    p_node = ca.MX.sym("p_node", ocp.parameters.n_node)
    node_weight = ca.MX.sym("node_weight", 2)
    p_global = ca.MX.sym("p_global", ocp.parameters.n_request)
    params = ca.MX.sym("p", eq.param_size(n))
    chain = Chain(z)
    y = chain.variable(slice(0, 2 * n))
    X = [chain.variable(slice(2 * n + j * nx, 2 * n + (j + 1) * nx)) for j in range(model.n_nodes)]
    samples, steps = [X[0]], []
    for j, (k, i) in enumerate(grid.intervals_along(list(range(n)))):
        x = X[j]
        for _ in range(grid.substeps):
            x, = chain.call(step_stage(n, k, grid.steps_per_segment), [x, y[i]], [params])
            samples.append(x)
            steps.append((k, i))
    dets = (_jacobi_sweep(chain, model, y, samples, steps, params) if ocp.stability_rows
            else [chain.constant(ca.DM(0, 1))])
    f, g = chain.call(leaf_stage(ocp), [y, X, samples, dets],
                      [p_node, node_weight, p_global, params])
    inputs = [z, p_node, node_weight, p_global]
    sigma, mu = ca.MX.sym("sigma"), ca.MX.sym("mu", g.size)
    stability = ocp.node_rows().get("stability")

    def hessian(label, multipliers):
        return ca.Function(label, inputs + [sigma, mu, params],
                           [chain.hessian([(f, sigma), (g, multipliers)])])
    return NodeBlocks(
        ca.Function(f"{name}_values", inputs + [params], [f.value, g.value]),
        ca.Function(f"{name}_grad", inputs + [params], [f.value, chain.gradient(f)]),
        ca.Function(f"{name}_jac", inputs + [params], [g.value, g.sensitivity]),
        hessian(f"{name}_hess", mu),
        hessian(f"{name}_partial_hess", without_rows(mu, stability)) if stability else None)


def _jacobi_sweep(chain: Chain, model, y, samples: list, steps: list, params) -> list:
    """det G at every sample (Quantities, base first) by the Jacobi back steps of
    ``stability.jacobi_determinants`` as chain stages, from W = [I; 0] at the tip: a tangent map
    stage and a back step stage per RK4 step (k, i) of ``steps`` (segment, its length y[i])."""
    n, steps_per_segment = model.n_tubes, model.grid.steps_per_segment
    nb = n - 1
    W = chain.constant(ca.vec(ca.vertcat(ca.DM.eye(nb), ca.DM.zeros(nb, nb))))
    dets = [chain.constant(1.0)]
    for j in range(len(steps) - 1, -1, -1):
        k, i = steps[j]
        if k == 1:   # tube 1 alone: M = I, W passes unchanged and det G = 1 (stability.py)
            dets.append(chain.constant(1.0))
            continue
        M, = chain.call(tangent_stage(n, k, steps_per_segment), [samples[j][7:], y[i]], [params])
        W, det = chain.call(back_stage(n), [M, W], [], back_stage_derivatives(n))
        dets.append(det)
    return dets[::-1]


def bound(blocks: NodeBlocks, params) -> NodeBlocks:
    """The blocks of :func:`chain_blocks` (or their compiled form) for one robot: MX Functions
    with the NodeBlocks inputs that call them with its parameter vector ``params`` (a constant)."""
    def bind(function: ca.Function) -> ca.Function:
        inputs = function.mx_in()[:-1]
        return ca.Function(f"{function.name()}_bound", inputs,
                           function.call([*inputs, ca.DM(params)]))
    return blocks.replaced(bind)


def evaluated_blocks(ocp, node: ca.Function, mode: str):
    """(NodeBlocks, Evaluation) for the evaluation ``mode`` of ``model.compiled.requested``: the
    chain blocks compiled (one library each, cached by the hash of their C), bound to the robot's
    parameters (:func:`bound`), else the SX blocks in CasADi's VM (built only then: their Hessian
    is most of an NLP build). The C holds no robot: the libraries of an N, discretisation and
    NLP variant serve every robot with N tubes (a second robot is a cache hit)."""
    stability = ocp.node_rows().get("stability")
    if mode == "interpreted":
        return (sx_blocks(node, stability),
                compiled.Evaluation(False, f"{compiled.SWITCH}=0 or compiled=False"))
    chained = chain_blocks(ocp, f"ocp_node_N{ocp.model.n_tubes}")
    # The values with finite-difference derivatives *declared*: nlpsol builds (never calls) a
    # gradient of f and g for the multipliers of p, which a library without derivatives fails.
    evaluations = []

    def evaluated(function):
        options = {"enable_fd": True} if function is chained.values else {}
        function, evaluation = compiled.evaluate(function, mode, options=options)
        evaluations.append(evaluation)
        return function
    blocks = chained.replaced(evaluated)
    if not all(evaluation.compiled for evaluation in evaluations):
        return sx_blocks(node, stability), next(e for e in evaluations if not e.compiled)
    evaluation = compiled.Evaluation(
        True, ", ".join(e.detail for e in evaluations),
        cache_hit=all(e.cache_hit for e in evaluations),
        compile_seconds=sum(e.compile_seconds for e in evaluations))
    return bound(blocks, ocp.model.params), evaluation
