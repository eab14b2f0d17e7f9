"""Newton's method with CasADi's backtracking line search, as an MX Function that generates to C.

CasADi's ``newton`` rootfinder (the forward kinematics' solver in the VM) cannot be generated to
C, and ``fast_newton``, which can, takes full steps: from the far starts of the multi-start
search (``KinematicsModel.equilibria``) it converges from 5 of 121 beta(0) where ``newton``
converges from 42-45 (Table 1 robot at 1.5 m). :func:`damped_newton` is ``newton``'s algorithm
(casadi/solvers/newton.cpp, CasADi 3.7-3.8) built from CasADi Functions::

    for at most max_iter iterations:
        g, dx = g(x), J(x)^-1 g(x);  stop if |g|_inf <= abstol or |dx|_inf <= abstol_step
        alpha = 1; while |g(x - alpha dx)|_inf > (1 - alpha/2) |g|_inf:
            stop (failed) if alpha |dx|_inf <= abstol_step; alpha = alpha / 2
        x = x - alpha dx

with the same iterates, but one evaluation less per iteration: a trial point's g and J are
evaluated together, and an accepted trial's serve the next iteration. The loops are ``fold``s of
``conditional``s in blocks (:func:`repeated`), so what follows convergence or an accepted trial is
skipped at run time for one test per block. One difference: the line search halves alpha at most
``MAX_HALVINGS`` times (``newton`` halves until alpha |dx| <= abstol_step; with x finite,
alpha |dx| falls below the rounding of x long before the cap, the trial x equals x and is
accepted there as in ``newton``).
"""

from __future__ import annotations

import math

import casadi as ca

MAX_HALVINGS = 100

# Status entries (element 0) of the loop states; 0 is the active one.
ITERATING, DONE, FAILED = 0, 1, 2
SEARCHING, ACCEPTED, REJECTED, SKIPPED = 0, 1, 2, 3


def repeated(step: ca.Function, count: int, name: str) -> ca.Function:
    """state -> state after ``count`` applications of ``step`` (state -> state) while
    state[0] == 0; later applications are skipped. A fold over blocks of about sqrt(count)
    conditional applications, each block itself conditional: once state[0] != 0, the rest costs one
    test per remaining block and within the current one."""
    s = ca.MX.sym("s", step.size1_in(0))
    keep = ca.Function(f"{name}_keep", [s], [s])

    def guarded(f, label):
        return ca.Function(label, [s], [ca.Function.conditional(f"{label}_if", [f], keep)(s[0], s)])

    block = max(1, math.isqrt(count))
    blocks = guarded(guarded(step, f"{name}_once").fold(block), f"{name}_block")
    parts = [blocks.fold(count // block)] + ([guarded(step, f"{name}_rest").fold(count % block)]
                                             if count % block else [])
    out = s
    for part in parts:
        out = part(out)
    return ca.Function(name, [s], [out])


def damped_newton(step: ca.Function, tol: float, max_iter: int, abstol_step: float = 1e-300,
                  name: str = "damped_newton") -> ca.Function:
    """(x0, *parameters) -> x: the root of g by the algorithm of the module docstring, for
    ``step``: (x, *parameters) -> (g(x), J(x)^-1 g(x)) (g and x of one size, the parameters
    vectors)."""
    nx = step.numel_in(0)
    sizes = [step.numel_in(i) for i in range(1, step.n_in())]
    n_params = sum(sizes)

    def split(state, offset):
        """The parameter vectors, stored in ``state`` from ``offset`` on."""
        parts = []
        for size in sizes:
            parts.append(state[offset:offset + size])
            offset += size
        return parts

    # ---- a line-search trial: [status, alpha, x_t, g_t, dx_t, x, dx, |g|, |dx|, parameters] ----
    ls = ca.MX.sym("ls", 4 + 5 * nx + n_params)
    alpha, x_k, dx = ls[1], ls[2 + 3 * nx:2 + 4 * nx], ls[2 + 4 * nx:2 + 5 * nx]
    g_norm, dx_norm = ls[2 + 5 * nx], ls[3 + 5 * nx]
    trial = x_k - alpha * dx
    g_t, dx_t = step(trial, *split(ls, 4 + 5 * nx))
    accepted = ca.norm_inf(g_t) <= (1 - alpha / 2) * g_norm
    status = ca.if_else(accepted, ACCEPTED,
                        ca.if_else(alpha * dx_norm <= abstol_step, REJECTED, SEARCHING))
    try_step = ca.Function(f"{name}_trial", [ls], [ca.vertcat(
        status, ca.if_else(accepted, alpha, alpha / 2), trial, g_t, dx_t, ls[2 + 3 * nx:])])
    line_search = repeated(try_step, MAX_HALVINGS, f"{name}_line_search")

    # ---- an iteration: [status, x, g(x), dx(x), parameters] --------------------------------------
    it = ca.MX.sym("it", 1 + 3 * nx + n_params)
    x_i, g_i, dx_i = it[1:1 + nx], it[1 + nx:1 + 2 * nx], it[1 + 2 * nx:1 + 3 * nx]
    g_norm, dx_norm = ca.norm_inf(g_i), ca.norm_inf(dx_i)
    converged = ca.logic_or(g_norm <= tol, dx_norm <= abstol_step)
    searched = line_search(ca.vertcat(ca.if_else(converged, SKIPPED, SEARCHING), 1, x_i, g_i,
                                      dx_i, x_i, dx_i, g_norm, dx_norm, it[1 + 3 * nx:]))
    result = searched[0]
    new_status = ca.if_else(result == SKIPPED, DONE,
                            ca.if_else(result == ACCEPTED, ITERATING, FAILED))
    point = ca.if_else(result == ACCEPTED, searched[2:2 + 3 * nx], it[1:1 + 3 * nx])
    iterate = ca.Function(f"{name}_iterate", [it],
                          [ca.vertcat(new_status, point, it[1 + 3 * nx:])])
    solve = repeated(iterate, max_iter, f"{name}_iterations")

    x0 = ca.MX.sym("x0", nx)
    p_mx = [ca.MX.sym(f"p{i}", size) for i, size in enumerate(sizes)]
    final = solve(ca.vertcat(ITERATING, x0, *step(x0, *p_mx), *p_mx))
    return ca.Function(name, [x0, *p_mx], [final[1:1 + nx]])
