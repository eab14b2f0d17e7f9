"""Compiled against interpreted NLP blocks (issue 17), in one process: the planner.

    .venv/bin/python bench/compiled_plan.py [--rounds 5] [--quick]

Prints the CPU line; the one-off build of the compiled node blocks (``PlannerOptions(compiled=
True)``) of the 6.1 plan and of N = 2 and 4 into a fresh cache directory (compile time), then the
cache hit of a second Planner and of another robot with two tubes (the C holds no robot); the 6.1
plan (bench/ocp.py's case: Table 1, lambda2 = 50, m = 10, FTL deviation) cold and warm (from
lambda2 = 100) on three paths, interleaved: compiled (NLP blocks and forward kinematics), the
interpreted path (everything in CasADi's VM, forward kinematics too: ``CTCR_COMPILED=0``, what a
machine without a C compiler runs, and the code before issue 17) and the NLP in the VM with the
forward kinematics compiled (``PlannerOptions()``'s default). For each: CPU of ``Planner.solve``
(verification included) and of its NLP function evaluations (the rest is IPOPT, MUMPS and
Python), the best of ``--rounds`` rounds, iterations and the J difference; then the cold plan for
m = 5..80 and for N = 2..4 tubes (a reach-by-penalty request on each robot, m = 10).
``--examples``: instead, every shipped example and paper-table variant (Tables 2 and 3, 6.2,
6.3, high_curvature_turn, the obstacle scenes) planned compiled and interpreted: statuses,
iterations, J difference.
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "bench")]

from ctcr_planner.model import KinematicsModel, load_robot  # noqa: E402
from ctcr_planner.model.compiled import SWITCH  # noqa: E402
from ctcr_planner.ocp import Planner, PlannerOptions, PlanProblem, Weights  # noqa: E402
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example  # noqa: E402
from machine import machine_line  # noqa: E402

DEVIATION = EXAMPLES_DIR / "6_1_ftl_deviation.yaml"
ROBOTS = {2: "two_tubes", 3: "table1", 4: "four_tubes"}


def cpu(fn):
    tic = time.process_time()
    value = fn()
    return value, time.process_time() - tic


# The three paths of the module docstring: (label, PlannerOptions.compiled, CTCR_COMPILED for the
# forward kinematics, read when the Planner's model is built).
PATHS = {"compiled": ("compiled", True, "1"),
         "interpreted": ("interpreted", False, "0"),
         "vm_nlp": ("NLP in the VM, FK compiled", False, "1")}


def planners(robot, m, paths=tuple(PATHS)):
    """{path: Planner} of the robot for each of ``paths`` (keys of PATHS)."""
    built = {}
    previous = os.environ.get(SWITCH)
    try:
        for path in paths:
            _, nlp, kinematics = PATHS[path]
            os.environ[SWITCH] = kinematics
            built[path] = Planner(robot, m, PlannerOptions(compiled=nlp))
            assert built[path].model.evaluation.compiled == (kinematics == "1"), path
    finally:
        if previous is None:
            del os.environ[SWITCH]
        else:
            os.environ[SWITCH] = previous
    return built


def compare(paths, problem, rounds, warm_from=None):
    """{path: (best CPU of solve, best CPU of the NLP function evaluations in it (IPOPT's
    callbacks, casadi's t_proc_nlp_*), result)}, rounds interleaved."""
    best = {path: [np.inf, np.inf, None] for path in paths}
    starts = {path: (planner.solve(warm_from) if warm_from is not None else None)
              for path, planner in paths.items()}
    for _ in range(rounds):
        for path, planner in paths.items():
            result, seconds = cpu(lambda: planner.solve(problem, warm_start=starts[path]))
            assert result.status.has_plan, result.message
            built = planner.built_nlp(problem)
            solver = built.warm if starts[path] is not None else built.cold
            ipopt = sum(v for k, v in solver.stats().items() if k.startswith("t_proc_nlp"))
            best[path] = [min(best[path][0], seconds), min(best[path][1], ipopt), result]
    return best


def report(label, best):
    fast, fast_ipopt, a = best["compiled"]
    print(f"  {label:28s} compiled {1e3 * fast:6.1f} ms (evaluations {1e3 * fast_ipopt:5.1f}), "
          f"{a.iterations} iterations, J {a.objective:.9f}")
    for path, (slow, slow_ipopt, b) in best.items():
        if path != "compiled":
            print(f"  {'':28s} {PATHS[path][0] + ':':27s} {1e3 * slow:6.1f} ms (evaluations "
                  f"{1e3 * slow_ipopt:5.1f}), ratio {slow / fast:4.1f}x (evaluations "
                  f"{slow_ipopt / fast_ipopt:4.1f}x); {b.iterations} iterations, J difference "
                  f"{a.objective - b.objective:+.1e}")


def one_off_build(label, robot, problem, intervals, other=None):
    """The compiled node blocks built into an empty cache, then by a second Planner (a hit), then
    for ``other`` (name, robot with as many tubes; a hit: the C holds no robot)."""
    builds = [("empty cache", robot), ("second Planner, same cache", robot)]
    if other is not None:
        builds.append((f"another robot ({other[0]}), same cache", other[1]))
    with tempfile.TemporaryDirectory() as directory:
        previous = os.environ.get("CTCR_CACHE_DIR")
        os.environ["CTCR_CACHE_DIR"] = directory
        try:
            for cache, robot in builds:
                planner = Planner(robot, intervals, PlannerOptions(compiled=True))
                tic = time.perf_counter()
                evaluation = planner.built_nlp(problem).ocp.evaluation
                wall = time.perf_counter() - tic
                how = ("cache hit" if evaluation.cache_hit
                       else f"compiled in {evaluation.compile_seconds:.1f} s")
                print(f"  {label}, {cache}: NLP build {wall:.2f} s wall, {how}")
        finally:
            if previous is None:
                del os.environ["CTCR_CACHE_DIR"]
            else:
                os.environ["CTCR_CACHE_DIR"] = previous


def example_cases():
    """(label, Example) of every shipped example and each of its paper-table variants."""
    for path in sorted(EXAMPLES_DIR.glob("*.yaml")):
        example = load_example(path)
        variants = example.data.get("variants") or {}
        if not variants:
            yield path.stem, example
        for key, values in variants.items():
            for value in values:
                yield f"{path.stem} {key}={value}", load_example(path, [f"{key}={value}"])


def compare_examples():
    """Each example planned compiled and interpreted (cold): statuses, iterations, J difference."""
    worst = 0.0
    for label, example in example_cases():
        pair = planners(example.robot, example.intervals, ("compiled", "interpreted"))
        a, b = (pair[path].solve(example.problem) for path in pair)
        difference = a.objective - b.objective
        worst = max(worst, abs(difference))
        print(f"  {label:32s} {a.status.name} / {b.status.name}, iterations {a.iterations} / "
              f"{b.iterations}, J {a.objective:.9f}, difference {difference:+.1e}")
    print(f"  largest |J difference| {worst:.1e}")


def reach_problem(robot):
    """A penalty reach request: from mid lengths at theta = 0 to the tip of another configuration."""
    n = robot.n_tubes
    L = np.full(n, min(t.max_length for t in robot.tubes) / (n + 1))
    y0 = np.concatenate([L, np.zeros(n)])
    y1 = np.concatenate([L * 1.3, np.linspace(0.3, -0.3, n)])
    target = KinematicsModel(robot).solve(y1).tip_position
    return PlanProblem(initial_controls=y0, target_position=target,
                       weights=Weights(lambda0=1.0, lambda3=1e-3), length_unit=0.01)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="m = 5..20 only")
    parser.add_argument("--examples", action="store_true",
                        help="only every shipped example (and paper-table variant) compiled "
                             "against the VM: iterations and J")
    args = parser.parse_args()
    print(machine_line())
    if args.examples:
        print("the shipped examples, cold, compiled / interpreted (everything in the VM):")
        compare_examples()
        return
    example = load_example(DEVIATION, ["lambda2=50"])
    neighbour = load_example(DEVIATION, ["lambda2=100"])
    print("one-off build of the compiled node blocks (5 libraries with stability rows: values, "
          "gradient, Jacobian, Hessian and the Hessian without the stability curvature):")
    one_off_build("6.1 plan (N = 3)", example.robot, example.problem, example.intervals)
    other = {2: ("high_curvature", load_robot(ROOT / "config" / "robots" / "high_curvature.yaml"))}
    for n in (2, 4):
        robot = load_robot(ROOT / "config" / "robots" / f"{ROBOTS[n]}.yaml")
        one_off_build(f"N = {n} ({ROBOTS[n]})", robot, reach_problem(robot), 10, other.get(n))
    print("6.1 plan (lambda2 = 50, m = 10), CPU per plan, best of interleaved rounds:")
    paths = planners(example.robot, example.intervals)
    report("cold", compare(paths, example.problem, args.rounds))
    report("warm (from lambda2 = 100)", compare(paths, example.problem, args.rounds,
                                                neighbour.problem))
    print("cold 6.1 plan against m:")
    for m in ((5, 10, 20) if args.quick else (5, 10, 20, 40, 80)):
        case = load_example(DEVIATION, ["lambda2=50", f"intervals={m}"])
        report(f"m = {m}", compare(planners(case.robot, m), case.problem, max(1, args.rounds // 2)))
    print("cold reach-by-penalty plan against N (m = 10):")
    for n, name in ROBOTS.items():
        robot = load_robot(ROOT / "config" / "robots" / f"{name}.yaml")
        report(f"N = {n} ({name})", compare(planners(robot, 10), reach_problem(robot),
                                            max(1, args.rounds // 2)))


if __name__ == "__main__":
    main()
