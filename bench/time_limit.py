"""How far a solve runs past its time limit (the tests assert the TIME_LIMIT status, not the clock).

    source scripts/env.sh && python bench/time_limit.py [--repeat 5]

The request of test_nodes' time-limit test (paper 6.1, lambda2 = 200, m = 20) is solved without a
limit (the baseline, same process) and with limits of 0.01 s to a half of the baseline's time; per
limit: the median solve time, its overshoot past the limit, and the ratio of the solve time to the
baseline's (IPOPT checks the limit once per iteration, so the overshoot is about one iteration).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import machine_line  # noqa: E402

from ctcr_planner.ocp import Planner, PlanStatus  # noqa: E402
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example  # noqa: E402

INTERVALS = 20


def median_solve(planner, problem, repeat: int, time_limit=None) -> tuple[float, set[str]]:
    """(median solve time [s], statuses) of ``repeat`` cold solves."""
    results = [planner.solve(problem, time_limit=time_limit) for _ in range(repeat)]
    return statistics.median(r.solve_time for r in results), {r.status.name for r in results}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="solves per limit (default 5)")
    args = parser.parse_args()
    print(machine_line(), flush=True)
    example = load_example(EXAMPLES_DIR / "6_1_ftl_deviation.yaml",
                           [f"intervals={INTERVALS}", "lambda2=200"])
    planner = Planner(example.robot, intervals=INTERVALS)
    planner.solve(example.problem)   # builds the NLP: the limits cover solving only
    baseline, statuses = median_solve(planner, example.problem, args.repeat, time_limit=3600.0)
    assert statuses == {PlanStatus.SUCCEEDED.name}, statuses
    print(f"6.1, lambda2 = 200, m = {INTERVALS}: unlimited solve {baseline:.3f} s (baseline)")
    print(f"{'limit s':>8} {'solve s':>8} {'overshoot s':>12} {'/ baseline':>10}  statuses")
    for limit in (0.01, 0.03, 0.1, baseline / 4, baseline / 2):
        solve, statuses = median_solve(planner, example.problem, args.repeat, time_limit=limit)
        print(f"{limit:8.3f} {solve:8.3f} {solve - limit:12.3f} {solve / baseline:10.2f}  "
              f"{', '.join(sorted(statuses))}")


if __name__ == "__main__":
    main()
