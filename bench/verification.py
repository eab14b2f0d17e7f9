"""The planner's verification batched over the nodes and intervals against the per-node path
(issue 17), in one process: ``PlanVerifier.classify`` of a solved plan, and the whole
``Planner.solve`` around it.

    .venv/bin/python bench/verification.py [--rounds 7] [--calls 20]

Batched (the planner's path): the node margins and NLP positions one mapped call each, the forward
kinematics at the nodes one mapped Newton (``KinematicsModel.solve_each``), the continuation a step
of every interval per call (``continuation.follow_many``). Per node (the path before): one call of
each Function per node, ``model.solve`` per node and ``follow`` per interval. Both classify the
same inputs (captured from one solve) and must give the same status, message, margin and
backbones (checked first). Cases: the 6.1 plan (Table 1, lambda2 = 50, m = 10, compiled NLP as
in bench/compiled_plan.py) cold and warm (from lambda2 = 100), and the guarded
high_curvature_turn example (its continuation halves: that interval goes on alone). CPU per call, the best of
``--rounds`` interleaved rounds of ``--calls`` calls each.
"""

import argparse
import contextlib
import copy
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from ctcr_planner.model.continuation import follow  # noqa: E402
from ctcr_planner.ocp import Planner, PlannerOptions  # noqa: E402
from ctcr_planner.ocp import verification  # noqa: E402
from ctcr_planner.ocp.examples import EXAMPLES_DIR, find_example, load_example  # noqa: E402
from machine import machine_line  # noqa: E402

DEVIATION = EXAMPLES_DIR / "6_1_ftl_deviation.yaml"


@contextlib.contextmanager
def per_node(verifier):
    """The verifier (and its model) on the per-node path while inside."""
    model, batched_follow = verifier.model, verification.follow_many

    def margins(controls, states):
        return np.array([float(np.min(np.asarray(verifier._jacobi_dets(X, y))))
                         for y, X in zip(controls, states)])

    def positions(controls, states):
        return np.array([np.asarray(verifier.backbone_positions(X, y)).T
                         for y, X in zip(controls, states)])

    def solve_each(Y, X0s=None):
        return (model.solve(y, X0=X) for y, X in zip(Y, X0s))

    def one_at_a_time(model, starts, ends, steps=None):
        return (follow(model, start, end, steps) for start, end in zip(starts, ends))

    verifier.node_margins, verifier.node_positions, model.solve_each = margins, positions, solve_each
    verification.follow_many = one_at_a_time
    try:
        yield
    finally:
        del verifier.node_margins, verifier.node_positions, model.solve_each
        verification.follow_many = batched_follow


def path(verifier, batched: bool):
    return contextlib.nullcontext() if batched else per_node(verifier)


def captured_classify(planner, problem, warm_start=None):
    """The arguments of the classify call of one solve (the result before it), and the solve's."""
    calls, classify = [], planner.verifier.classify

    def recording(result, *args):
        calls.append((copy.copy(result), args))
        return classify(result, *args)

    planner.verifier.classify = recording
    try:
        solved = planner.solve(problem, warm_start=warm_start)
    finally:
        del planner.verifier.classify
    assert len(calls) == 1, f"{len(calls)} classify calls"
    return calls[0], solved


def same(a, b) -> bool:
    return (a.status == b.status and a.message == b.message
            and a.stability_margin == b.stability_margin
            and all(np.array_equal(x.X, y.X) for x, y in zip(a.backbones, b.backbones, strict=True)))


def best_cpu(fn, calls: int) -> float:
    tic = time.process_time()
    for _ in range(calls):
        fn()
    return (time.process_time() - tic) / calls


def classify_case(label, planner, problem, rounds, calls, warm_start=None):
    (result, args), _ = captured_classify(planner, problem, warm_start)
    verifier = planner.verifier
    outcomes = {}
    for batched in (True, False):
        with path(verifier, batched):
            outcomes[batched] = verifier.classify(copy.copy(result), *args)
    assert same(outcomes[True], outcomes[False]), (outcomes[True].message, outcomes[False].message)
    best = {True: np.inf, False: np.inf}
    for _ in range(rounds):
        for batched in (True, False):
            copies = [copy.copy(result) for _ in range(calls)]
            with path(verifier, batched):
                best[batched] = min(best[batched], best_cpu(
                    lambda: verifier.classify(copies.pop(), *args), calls))
    print(f"  {label:34s} classify batched {1e3 * best[True]:5.2f} ms, per node "
          f"{1e3 * best[False]:5.2f} ms, ratio {best[False] / best[True]:4.2f}x "
          f"({outcomes[True].status.name}, identical)")


def solve_case(label, planner, problem, rounds, warm_start=None):
    best = {True: np.inf, False: np.inf}
    for _ in range(rounds):
        for batched in (True, False):
            with path(planner.verifier, batched):
                best[batched] = min(best[batched], best_cpu(
                    lambda: planner.solve(problem, warm_start=warm_start), 1))
    print(f"  {label:34s} Planner.solve batched {1e3 * best[True]:6.1f} ms, per node "
          f"{1e3 * best[False]:6.1f} ms, saved {1e3 * (best[False] - best[True]):4.1f} ms")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=20)
    args = parser.parse_args()
    print(machine_line())
    example = load_example(DEVIATION, ["lambda2=50"])
    neighbour = load_example(DEVIATION, ["lambda2=100"])
    planner = Planner(example.robot, example.intervals, PlannerOptions(compiled=True))
    warm = planner.solve(neighbour.problem)
    print(f"forward kinematics: {planner.model.evaluation}")
    print("CPU per call, best of interleaved rounds:")
    classify_case("6.1 cold", planner, example.problem, args.rounds, args.calls)
    classify_case("6.1 warm (from lambda2 = 100)", planner, example.problem, args.rounds,
                  args.calls, warm)
    turn = load_example(find_example("high_curvature_turn"))
    turning = Planner(turn.robot, turn.intervals)
    classify_case("high_curvature_turn (guarded)", turning, turn.problem, args.rounds, args.calls)
    solve_case("6.1 cold", planner, example.problem, args.rounds)
    solve_case("6.1 warm (from lambda2 = 100)", planner, example.problem, args.rounds, warm)


if __name__ == "__main__":
    main()
