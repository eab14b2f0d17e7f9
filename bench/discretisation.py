"""Discretisation of the BVP (6)-(7): RK4 multiple shooting vs Legendre collocation, measured.

    source scripts/env.sh
    python bench/discretisation.py [--configs 10] [--repeat 20] [--target 1e-8]

Issue 3 asked that the choice "collocation or multiple shooting" be justified by measurement;
the product (ctcr_planner/model/kinematics.py) uses fixed-step RK4 multiple shooting in
normalised arclength. This script builds, here only (a measured alternative, not product code),
an orthogonal collocation discretisation of the *same* ODE -- ``equations.rhs`` per segment,
``equations.base_conditions``, segments ordered from the base S_N, ..., S_1, each mapped to
sigma in [0, 1] with d/dsigma = L_k f_k(x) -- with Gauss-Legendre points
(``casadi.collocation_points(d, 'legendre')``), ``elements`` equal elements per segment, and the
usual layout: per element the start state and d collocation states, the end state by the
Lagrange extrapolation x(1), continuity to the next element's start state.

Both schemes are square systems g(v, y) = 0 in all their unknowns v, which is exactly what each
would add to the OCP's NLP per pseudo-time node (variables = equality constraints = unknowns).
On the Table 1 robot, at the paper's initial configuration and random non-planar
configurations within the length bounds (as test/test_kinematics_reference.py), it measures

1. the max tip-position error vs the independent scipy reference (test/reference_bvp.py,
   rtol = 1e-11, itself accurate to about 1e-11 m);
2. the number of unknowns;
3. the time of one forward-kinematics solve by Newton on the full system (CasADi rootfinder
   'newton', exact sparse Jacobian, csparse, tolerance 1e-12 on the residual max-norm), all
   schemes in the same process from the same initial guess: the forward sweep with beta(0) = 0
   (``model.initial_guess``), which for collocation is that sweep sampled at its points.
   Guess construction is not timed; the time is that of the fastest of ``--repeat`` passes.
   (The product's stand-alone FK condenses the shooting system onto beta(0); its time is
   printed below the table for context.)

The closing line is computed from the numbers: among the schemes reaching the target tip error,
the one with the fewest unknowns, the fastest, and what the cheapest variant of the other
family reaching it costs relative to the first.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

from ctcr_planner.model import KinematicsModel, load_robot  # noqa: E402
from ctcr_planner.model import equations as eq  # noqa: E402
from reference_bvp import reference_solve  # noqa: E402
from test_kinematics_reference import random_configs  # noqa: E402

SHOOTING = [(1, 2), (1, 4), (1, 8), (2, 4), (1, 16)]        # (intervals_per_segment, substeps)
COLLOCATION = [(2, 1), (2, 2), (2, 4), (3, 1), (3, 2), (3, 4)]  # (degree, elements per segment)
PAPER_Y0 = np.array([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])   # section 6, y(0) in SI (notes 9, 10)
NEWTON_OPTIONS = {"abstol": 1e-12, "abstolStep": 1e-300, "max_iter": 25,
                  "error_on_fail": False, "linear_solver": "csparse"}


@dataclass
class Scheme:
    """A discretisation as a square system: residual(v, y) -> g with v.size == unknowns;
    guess(y) -> v0 (numpy); the tip position is v[-nx:][:3] (last node) in every layout."""

    name: str
    family: str
    unknowns: int
    nx: int
    residual: ca.Function
    guess: Callable[[np.ndarray], np.ndarray]

    def tip(self, v) -> np.ndarray:
        return np.asarray(v).ravel()[-self.nx:][:3]


# ---- RK4 multiple shooting: the product's residual, unchanged ---------------------------------

def shooting_scheme(robot, intervals: int, substeps: int) -> Scheme:
    model = KinematicsModel(robot, intervals_per_segment=intervals, substeps=substeps)
    v, y = ca.SX.sym("v", model.nx * model.n_nodes), ca.SX.sym("y", 2 * robot.n_tubes)
    g = model.residual(ca.reshape(v, model.nx, model.n_nodes), y, model.params)
    return Scheme(f"RK4 shooting {intervals}x{substeps}", "multiple shooting", v.numel(), model.nx,
                  ca.Function("g", [v, y], [g]),
                  lambda yy: model.initial_guess(yy).ravel(order="F"))


# ---- Legendre collocation, built here ---------------------------------------------------------

def lagrange_matrices(tau):
    """For the Lagrange basis on the points tau (tau[0] = 0): C[j, r] = l_j'(tau_r) and
    D[j] = l_j(1), so x'(tau_r) ~ sum_j C[j, r] x_j and x(1) ~ sum_j D[j] x_j."""
    m = len(tau)
    C, D = np.zeros((m, m)), np.zeros(m)
    for j in range(m):
        lj = np.poly1d([1.0])
        for r in range(m):
            if r != j:
                lj *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = lj(1.0)
        C[j] = np.polyder(lj)(tau)
    return C, D


class LegendreCollocation:
    """Orthogonal collocation of the normalised-arclength BVP, ``elements`` per segment.

    Unknowns, element by element from the base: v = [x_0, Xc_0 (nx x d), x_1, Xc_1, ..., x_E]
    with x_e the state at element starts (x_E the tip): nx (E (d + 1) + 1) unknowns for
    E = N * elements elements. Residual: base conditions (7), per element the d collocation
    equations sum_j C[j, r] x_j - h L_k f_k(x_r) (h = 1 / elements) and continuity
    x_{e+1} - sum_j D[j] x_j, then beta(l_1) = 0.
    """

    def __init__(self, robot, degree: int, elements: int):
        self.robot, self.n, self.d, self.elements = robot, robot.n_tubes, degree, elements
        self.nx = eq.state_size(self.n)
        self.tau = np.array([0.0, *ca.collocation_points(degree, "legendre")])
        self.C, self.D = lagrange_matrices(self.tau)
        self.n_elements = self.n * elements
        self.unknowns = self.nx * (self.n_elements * (degree + 1) + 1)
        self.params = robot.params()
        self._element = [self._element_function(k) for k in range(1, self.n + 1)]
        # the guess: the product's beta(0) = 0 sweep, dense (RK4 sub-steps), on the same elements
        self._sweep = KinematicsModel(robot, intervals_per_segment=elements, substeps=8)
        Xs, ys = ca.SX.sym("X", self.nx, self._sweep.n_nodes), ca.SX.sym("y", 2 * self.n)
        bb = self._sweep.backbone_expressions(Xs, ys)
        self._dense = ca.Function("dense", [Xs, ys], [ca.vertcat(bb["r"], bb["q"], bb["alpha"],
                                                                 bb["beta"])])

    def _element_function(self, k: int) -> ca.Function:
        """(x_start, Xc, L_k) -> (collocation residuals nx x d, x at the element end) in S_k."""
        x0, Xc = ca.SX.sym("x0", self.nx), ca.SX.sym("Xc", self.nx, self.d)
        L, p = ca.SX.sym("L"), ca.SX.sym("p", self.params.size)
        pts = ca.horzcat(x0, Xc)
        h = 1.0 / self.elements
        res = [ca.mtimes(pts, self.C[:, r]) - h * L * eq.rhs(pts[:, r], p, self.n, k)
               for r in range(1, self.d + 1)]
        return ca.Function(f"colloc_S{k}", [x0, Xc, L, p],
                           [ca.horzcat(*res), ca.mtimes(pts, self.D)])

    def _segments_along(self, y):
        return [(k, y[k - 1]) for k in range(self.n, 0, -1) for _ in range(self.elements)]

    def _split(self, v):
        """(element start states x_0..x_E, collocation blocks Xc_0..Xc_{E-1}) of v."""
        nx, d, step = self.nx, self.d, self.nx * (self.d + 1)
        starts = [v[e * step:e * step + nx] for e in range(self.n_elements + 1)]
        colloc = [ca.reshape(v[e * step + nx:(e + 1) * step], nx, d)
                  for e in range(self.n_elements)]
        return starts, colloc

    def scheme(self) -> Scheme:
        v, y = ca.SX.sym("v", self.unknowns), ca.SX.sym("y", 2 * self.n)
        starts, colloc = self._split(v)
        base = eq.base_conditions(y, self.n)
        g = [starts[0][:base.shape[0]] - base]
        for e, (k, L) in enumerate(self._segments_along(y)):
            res, x_end = self._element[k - 1](starts[e], colloc[e], L, self.params)
            g += [ca.vec(res), starts[e + 1] - x_end]
        g.append(starts[-1][7 + self.n - 1:])
        return Scheme(f"Legendre d={self.d}, {self.elements} el/seg", "collocation", self.unknowns,
                      self.nx,
                      ca.Function("g", [v, y], [ca.vertcat(*g)]), self.guess)

    def guess(self, y) -> np.ndarray:
        """The beta(0) = 0 sweep (``initial_guess`` of the product model on the same elements),
        sampled at the element starts and, by interpolation of its RK4 sub-steps, at tau_r."""
        S = np.array(self._dense(self._sweep.initial_guess(y), y))
        m = self._sweep.substeps
        grid = np.linspace(0.0, 1.0, m + 1)
        blocks = []
        for e in range(self.n_elements):
            piece = S[:, e * m:(e + 1) * m + 1]
            blocks.append(np.array([np.interp(self.tau, grid, row) for row in piece]))
        blocks.append(S[:, -1:])
        return np.concatenate([b.ravel(order="F") for b in blocks])


# ---- measurement -------------------------------------------------------------------------------

@dataclass
class Result:
    scheme: Scheme
    max_error: float
    ms_per_solve: float
    iterations: float
    failures: int


def measure(scheme: Scheme, ys, tips, repeat: int) -> Result:
    """Newton on the full system from scheme.guess(y), for every y; tip errors vs ``tips``."""
    newton = ca.rootfinder("newton", "newton", scheme.residual, NEWTON_OPTIONS)
    guesses = [scheme.guess(y) for y in ys]
    errors, iters, failures = [], [], 0
    for y, v0, tip in zip(ys, guesses, tips):
        v = np.array(newton(v0, y)).ravel()
        iters.append(newton.stats()["iter_count"])
        residual = np.abs(np.array(scheme.residual(v, y))).max()
        if not np.isfinite(residual) or residual > 1e3 * NEWTON_OPTIONS["abstol"]:
            failures += 1
            continue
        errors.append(np.abs(scheme.tip(v) - tip).max())
    ms = best_pass_ms(lambda: [newton(v0, y) for y, v0 in zip(ys, guesses)], len(ys), repeat)
    return Result(scheme, max(errors, default=np.nan), ms, float(np.mean(iters)), failures)


def best_pass_ms(one_pass: Callable[[], object], solves: int, repeat: int) -> float:
    """ms per solve of the fastest of ``repeat`` passes (robust to load on shared cores)."""
    times = []
    for _ in range(repeat):
        tic = time.perf_counter()
        one_pass()
        times.append(time.perf_counter() - tic)
    return min(times) / solves * 1e3


def product_fk_ms(robot, ys, repeat: int) -> float:
    """ms per solve of the product's condensed Newton (KinematicsModel.solve, default 1x8)."""
    model = KinematicsModel(robot)
    return best_pass_ms(lambda: [model.solve(y) for y in ys], len(ys), repeat)


def print_table(results):
    print(f"{'scheme':28s} {'unknowns':>8s} {'max tip error [m]':>18s} {'ms per solve':>13s} "
          f"{'Newton it':>10s} {'failed':>7s}")
    for r in results:
        print(f"{r.scheme.name:28s} {r.scheme.unknowns:8d} {r.max_error:18.2e} "
              f"{r.ms_per_solve:13.3f} {r.iterations:10.1f} {r.failures:7d}")


def conclusion(results, target: float) -> str:
    """Among the schemes reaching ``target``: the one with the fewest unknowns (ties: faster),
    the fastest, and the cheapest (fewest unknowns) variant of the other family."""
    ok = [r for r in results if r.failures == 0 and r.max_error <= target]
    if not ok:
        return f"conclusion: no scheme reaches a max tip error <= {target:.0e} m"
    best = min(ok, key=lambda r: (r.scheme.unknowns, r.ms_per_solve))
    fastest = min(ok, key=lambda r: r.ms_per_solve)
    text = (f"conclusion: at max tip error <= {target:.0e} m the fewest unknowns is "
            f"{best.scheme.name} ({best.scheme.unknowns}, {best.max_error:.1e} m, "
            f"{best.ms_per_solve:.3f} ms), the fastest {fastest.scheme.name}")
    other = [r for r in ok if r.scheme.family != best.scheme.family]
    if other:
        o = min(other, key=lambda r: (r.scheme.unknowns, r.ms_per_solve))
        text += (f"; the cheapest {o.scheme.family} reaching it, {o.scheme.name}, needs "
                 f"{o.scheme.unknowns / best.scheme.unknowns:.1f}x the unknowns and "
                 f"{o.ms_per_solve / best.ms_per_solve:.1f}x the time")
    else:
        text += f"; no {'collocation' if best.scheme.family != 'collocation' else 'shooting'} " \
                "variant reaches it"
    verdict = best.scheme.family if fastest.scheme.family == best.scheme.family else "neither"
    return text + f" -> {verdict} measured cheaper on both counts."


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default=str(ROOT / "config" / "robots" / "table1.yaml"))
    ap.add_argument("--configs", type=int, default=10, help="random configurations (+ paper y0)")
    ap.add_argument("--repeat", type=int, default=20, help="timed passes (the fastest counts)")
    ap.add_argument("--target", type=float, default=1e-8, help="tip error target [m]")
    args = ap.parse_args()
    robot = load_robot(args.robot)
    ys = [PAPER_Y0, *random_configs(robot, args.configs, seed=5)] if robot.n_tubes == 3 \
        else random_configs(robot, args.configs, seed=5)
    tips = [reference_solve(robot, y)["tip_position"] for y in ys]
    schemes = ([shooting_scheme(robot, m, s) for m, s in SHOOTING]
               + [LegendreCollocation(robot, d, e).scheme() for d, e in COLLOCATION])
    results = [measure(s, ys, tips, args.repeat) for s in schemes]
    print(f"robot {robot.name} (N = {robot.n_tubes}, nx = {eq.state_size(robot.n_tubes)}), "
          f"{len(ys)} configurations, full-system Newton from the beta(0) = 0 sweep, "
          f"tip error vs scipy rtol=1e-11")
    print_table(results)
    print(f"(context: product FK, condensed Newton on beta(0), RK4 1x8: "
          f"{product_fk_ms(robot, ys, args.repeat):.3f} ms per solve)")
    print(conclusion(results, args.target))


if __name__ == "__main__":
    main()
