"""Benchmark of the optimal-control planner (issue 4): ``python bench/ocp.py [--quick]``.

1. Section 6.1 (FTL deviation, lambda2 = 50, m = 10): NLP build time, cold solve, warm-started
   solve (from the neighbouring request lambda2 = 100), against a baseline in the same run that
   does what the paper did: a reduced NLP in the controls y(t_1..t_m) only, a nested
   forward-kinematics solve (``model.solve``) at every time node for every objective evaluation,
   gradients by forward finite differences, scipy SLSQP. Both evaluate the same objective
   Function, so the objective values are comparable; the ratio of solve times is printed.
2. The same for the swept area (15), lambda2 = 5 (planner only); and requests that differ only in
   the FTL reference y_FTL of (13), an NLP parameter: one build serves them all.
3. Derivative strategies for the same NLP: CasADi's MX AD, expanded SX, and the assembled block
   derivatives of ``TranscribedOcp`` (build and solve time).
4. Overhead of the per-iteration callback.
5. Build and cold solve time against m = 5, 10, 20, 40, 80.
6. Shared builds (``Planner(share_builds=True)``): a further Planner against one built on its
   own, and two requests solved by two such Planners in two threads against the same two solves
   one after the other (CasADi releases the GIL while it evaluates and IPOPT runs).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ctcr_planner.model import KinematicsError   # noqa: E402
from ctcr_planner.ocp import Planner, PlanStatus   # noqa: E402
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example   # noqa: E402
from ctcr_planner.ocp.solver import IPOPT_OPTIONS   # noqa: E402

DEVIATION = EXAMPLES_DIR / "6_1_ftl_deviation.yaml"
SWEPT = EXAMPLES_DIR / "6_1_swept_area.yaml"


def timed(fun, *args, **kwargs):
    tic = time.perf_counter()
    value = fun(*args, **kwargs)
    return value, time.perf_counter() - tic


def median_solve(planner, problem, repeats, **kwargs):
    """Median wall time of ``repeats`` solves (and the last result)."""
    times, result = [], None
    for _ in range(repeats):
        result = planner.solve(problem, **kwargs)
        assert result.status.has_plan, result.message
        times.append(result.solve_time)
    return result, float(np.median(times))


class NestedFiniteDifferenceBaseline:
    """The paper's method: y(t_1..t_m) as the only variables, forward kinematics nested in every
    objective evaluation, forward-difference gradients, SLSQP with the length bounds (9).

    The variables are scaled to the example's length unit (as the paper's were); a configuration
    whose forward kinematics fails (SLSQP's first steps can leave the stable range) gets the
    objective FAILED_FK so that the line search backs off.
    """

    FAILED_FK = 1e6

    def __init__(self, planner: Planner, problem, step: float = 1e-7):
        self.planner, self.problem, self.step = planner, problem, step
        self.built = planner.built_nlp(problem)
        self.p = planner.nlp_arguments(problem)["p"]
        self.m, self.n = planner.intervals, planner.robot.n_tubes
        self.scale = np.concatenate([np.full(self.n, problem.length_unit), np.ones(self.n)])
        self.evaluations = 0

    def objective(self, z):
        self.evaluations += 1
        Y = z.reshape((2 * self.n, self.m), order="F") * self.scale[:, None]
        Y = np.column_stack([self.problem.initial_controls, Y])
        Y[:self.n] = np.maximum(Y[:self.n], 0.0)
        try:
            X = [self.planner.model.solve(y).X for y in Y.T]  # nested forward kinematics per node
        except KinematicsError:
            return self.FAILED_FK
        V = np.diff(Y, axis=1) * self.m                         # central differences (18)
        w = self.built.ocp.variables.pack(Y, V, X)
        return float(self.built.ocp.report(w, self.p)[0])

    def gradient(self, z):
        f0 = self.objective(z)
        grad = np.empty_like(z)
        for i in range(z.size):
            e = np.zeros_like(z)
            e[i] = self.step
            grad[i] = (self.objective(z + e) - f0) / self.step
        return grad

    def solve(self):
        n, m = self.n, self.m
        A, ub = self.planner.robot.length_bounds()
        A_node = np.hstack([A[n:] * self.problem.length_unit, np.zeros((n, n))])
        A_all, ub_all = np.kron(np.eye(m), A_node), np.tile(ub[n:], m)
        z0 = np.tile(self.problem.initial_controls / self.scale, m)
        bounds = [(0.0, None) if i % (2 * n) < n else (None, None) for i in range(z0.size)]
        result = minimize(self.objective, z0, jac=self.gradient, method="SLSQP", bounds=bounds,
                          constraints=[{"type": "ineq", "fun": lambda z: ub_all - A_all @ z,
                                        "jac": lambda z: -A_all}],
                          options={"maxiter": 1000, "ftol": 1e-10})
        return result


def section_6_1(quick: bool):
    example = load_example(DEVIATION, ["lambda2=50"])
    neighbour = load_example(DEVIATION, ["lambda2=100"])
    planner = Planner(example.robot, example.intervals)
    _, build = timed(planner.built_nlp, example.problem)
    cold, cold_time = median_solve(planner, example.problem, 5)
    previous = planner.solve(neighbour.problem)
    warm, warm_time = median_solve(planner, example.problem, 5, warm_start=previous)
    print(f"6.1 FTL deviation, lambda2 = 50, m = {example.intervals}: NLP {planner.build_count} build "
          f"{build:.2f} s")
    print(f"  planner cold: {cold_time:.3f} s, {cold.iterations} iterations, J = {cold.objective:.6f}")
    print(f"  planner warm (from lambda2 = 100): {warm_time:.3f} s, {warm.iterations} iterations, "
          f"J = {warm.objective:.6f}")
    if quick:
        return
    baseline = NestedFiniteDifferenceBaseline(planner, example.problem)
    answer, baseline_time = timed(baseline.solve)
    print(f"  baseline (nested FK, forward FD, SLSQP): {baseline_time:.2f} s, {answer.nit} iterations, "
          f"{baseline.evaluations} objective evaluations (each m FK solves), J = {answer.fun:.6f}, "
          f"{answer.message}")
    print(f"  ratio baseline / planner: cold {baseline_time / cold_time:.0f}x, warm "
          f"{baseline_time / warm_time:.0f}x; objective planner - baseline = "
          f"{cold.objective - answer.fun:+.2e}")


def swept_area():
    example = load_example(SWEPT, ["lambda2=5"])
    neighbour = load_example(SWEPT, ["lambda2=10"])
    planner = Planner(example.robot, example.intervals)
    _, build = timed(planner.built_nlp, example.problem)
    cold, cold_time = median_solve(planner, example.problem, 3)
    warm, warm_time = median_solve(planner, example.problem, 3, warm_start=planner.solve(neighbour.problem))
    print(f"6.1 swept area, lambda2 = 5, m = 10: build {build:.2f} s, cold {cold_time:.3f} s "
          f"({cold.iterations} it), warm {warm_time:.3f} s ({warm.iterations} it), J = {cold.objective:.6f}")


def new_references():
    """Requests differing only in y_FTL (6.1, lambda2 = 50): request time, builds."""
    example = load_example(DEVIATION, ["lambda2=50"])
    planner = Planner(example.robot, example.intervals)
    _, build = timed(planner.built_nlp, example.problem)
    times = []
    for theta1 in (0.3, 0.5, 0.7, 0.9):   # FTL: relative angles pi (paper-notes 9: theta, then L)
        reference = f"[{theta1}, {theta1 + np.pi}, {theta1 + np.pi}, 0.4, 0.6, 0.5]"
        problem = load_example(DEVIATION, ["lambda2=50", f"reference_controls={reference}"]).problem
        result, seconds = timed(planner.solve, problem)
        assert result.status.has_plan, result.message
        times.append(seconds)
    print(f"4 requests with new y_FTL (6.1, lambda2 = 50): {planner.build_count} NLP build ({build:.2f} s "
          f"before the first), request time incl. verification median {np.median(times):.3f} s, "
          f"max {max(times):.3f} s")


def derivative_strategies():
    """The same NLP and IPOPT settings with three ways of computing its derivatives."""
    example = load_example(DEVIATION, ["lambda2=50"])
    planner = Planner(example.robot, example.intervals)
    built, transcription = timed(planner.built_nlp, example.problem)
    ocp = built.ocp
    arguments = planner.nlp_arguments(example.problem)
    y0, m = example.problem.initial_controls, example.intervals
    x0 = ocp.variables.pack(np.tile(y0[:, None], (1, m + 1)), np.zeros((y0.size, m)),
                            [planner.model.solve(y0).X] * (m + 1))
    base = {"ipopt": IPOPT_OPTIONS, "print_time": False}
    print(f"derivative strategy (6.1, m = 10): nlpsol build s, solve s, iterations "
          f"(transcription incl. the block derivatives and 2 IPOPT instances: {transcription:.2f} s)")
    for name, options in [("CasADi MX AD", {}), ("CasADi expanded SX", {"expand": True}),
                          ("assembled block derivatives", ocp.derivatives)]:
        solver, build = timed(ca.nlpsol, "bench", "ipopt", ocp.nlp, {**base, **options})
        _, solve = timed(solver, x0=x0, **arguments)
        print(f"  {name:30s} {build:6.2f} {solve:7.3f} {solver.stats()['iter_count']:4d}")


def callback_overhead():
    example = load_example(DEVIATION, ["lambda2=50"])
    planner = Planner(example.robot, example.intervals)
    plain, t_plain = median_solve(planner, example.problem, 5)
    calls = []
    with_callback, t_callback = median_solve(planner, example.problem, 5,
                                             callback=lambda progress: calls.append(progress) and None)
    per_iteration = (t_callback - t_plain) / max(with_callback.iterations, 1)
    print(f"callback overhead: {t_plain:.4f} s without, {t_callback:.4f} s with a Python callback "
          f"({with_callback.iterations} iterations): {1e6 * per_iteration:+.0f} us per iteration")
    assert plain.status == PlanStatus.SUCCEEDED or plain.status.has_plan


def scaling(intervals):
    print("m sweep (6.1 FTL deviation, lambda2 = 50): m, build s, cold solve s, iterations, J")
    for m in intervals:
        example = load_example(DEVIATION, ["lambda2=50", f"intervals={m}"])
        planner = Planner(example.robot, m)
        _, build = timed(planner.built_nlp, example.problem)
        result = planner.solve(example.problem)
        print(f"  {m:3d} {build:7.2f} {result.solve_time:8.3f} {result.iterations:5d} "
              f"{result.objective:10.5f} {result.status.name}")


def build_planner(example, share_builds: bool):
    """A new Planner of ``example`` with its NLP built (the CPU a node pays at start-up)."""
    planner = Planner(example.robot, example.intervals, share_builds=share_builds)
    planner.built_nlp(example.problem)
    return planner


def solve_in_threads(pairs):
    """Solve each (planner, problem) pair in its own thread, all at once: (results, wall time)."""
    pairs = list(pairs)
    results = [None] * len(pairs)

    def solve(i):
        results[i] = pairs[i][0].solve(pairs[i][1])
    threads = [threading.Thread(target=solve, args=(i,)) for i in range(len(pairs))]
    tic = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return results, time.perf_counter() - tic


def shared_builds():
    print("shared builds (m = 10): CPU of a new Planner with its NLP; two solves in threads")
    for path, weight in ((DEVIATION, "lambda2=50"), (SWEPT, "lambda2=5")):
        example = load_example(path, [weight])
        build_planner(example, share_builds=True)   # fills the process-wide caches
        tic = time.process_time()
        own = build_planner(example, share_builds=False)
        alone = time.process_time() - tic
        tic = time.process_time()
        further = build_planner(example, share_builds=True)
        shared = time.process_time() - tic
        print(f"  {path.stem}: own build {alone:.3f} s, further shared Planner {shared:.3f} s, "
              f"ratio {alone / shared:.0f}x")
        problems = [example.problem, load_example(path, [weight, "target_position=[-0.5, 0.2, 1.0]"]).problem]
        serial = sum(timed(own.solve, problem)[1] for problem in problems)
        results, parallel = solve_in_threads(zip((own, further), problems))
        assert all(result.status.has_plan for result in results), [r.message for r in results]
        print(f"    two solves: one after the other {serial:.3f} s, in two threads {parallel:.3f} s, "
              f"ratio {serial / parallel:.2f}x")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the baseline and large m")
    args = parser.parse_args(argv)
    section_6_1(args.quick)
    swept_area()
    new_references()
    if not args.quick:
        derivative_strategies()
    callback_overhead()
    scaling([5, 10, 20] if args.quick else [5, 10, 20, 40, 80])
    shared_builds()


if __name__ == "__main__":
    main()
