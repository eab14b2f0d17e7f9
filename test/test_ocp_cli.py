"""The plan and paper-tables verbs: in process (the ``cli`` fixture), and the installed console
script as a process (sourced and not)."""

import functools
import json
import re
import subprocess
import sys
from pathlib import Path

import objective_reference as independent
import pytest

from ctcr_planner.ocp import Planner, PlanStatus
from ctcr_planner.ocp import cli as ocp_cli
from ctcr_planner.ocp.examples import EXAMPLES_DIR, load_example

EXAMPLE = str(Path(__file__).resolve().parents[1] / "config" / "examples" / "6_3_reorient.yaml")


def test_plan_prints_json_with_the_documented_keys(cli):
    done = cli("plan", EXAMPLE, "--set", "intervals=4", "--set", "lambda=0.5", "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    for key in ("status", "objective", "M1", "J1", "J2", "J3", "tip_position_error",
                "tip_tangent_error_deg", "iterations", "solve_time_s", "y"):
        assert key in result
    assert result["status"] == "SUCCEEDED"
    assert len(result["y"]) == 5 and len(result["y"][0]) == 6
    assert result["y"][0] == pytest.approx([0.04, 0.06, 0.05, 0.5, 3.64, 3.84])   # section 6, SI


def test_plan_rejects_an_invalid_override(cli):
    done = cli("plan", EXAMPLE, "--set", "lambda0=-1", "--json")
    assert done.returncode == 1
    result = json.loads(done.stdout)
    assert result["status"] == "INVALID_REQUEST" and "lambda0" in result["message"]


@pytest.mark.parametrize("sourced", [True, False], ids=["sourced", "unsourced-shell"])
def test_installed_console_script_plans_a_shipped_example_by_name_outside_the_repository(tmp_path, sourced):
    """The shipped examples come from the installed share/ctcr_planner/config (not site-packages),
    found through the ament index, or, in a shell without AMENT_PREFIX_PATH, next to the package's
    install prefix."""
    script = Path(sys.prefix) / "bin" / "ctcr-planner"
    assert script.is_file(), f"{script}: console script not installed (source scripts/env.sh)"
    env = None if sourced else {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    done = subprocess.run([str(script), "plan", "6_3_reorient", "--set", "intervals=2", "--json"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["status"] == "SUCCEEDED"


def test_plan_names_the_shipped_examples_for_an_unknown_one(tmp_path, monkeypatch, cli):
    monkeypatch.chdir(tmp_path)
    done = cli("plan", "no_such_example")
    assert done.returncode == 1 and done.stderr.count("\n") == 1, done.stderr
    assert "6_3_reorient" in done.stderr


@pytest.mark.parametrize("content, overrides, words", [
    (None, ["initial_controls=[0.5,3.64,3.84,-0.4,0.6,0.5]"], "initial_controls: negative segment lengths"),
    ("robot: [../robots/table1.yaml\n", [], "not valid YAML"),
    ("- just\n- a list\n", [], "expected a YAML mapping"),
    (None, ["lambda0=[1"], "--set lambda0: not a YAML value"),
])
def test_plan_reports_a_bad_example_in_one_line_without_traceback(tmp_path, content, overrides, words,
                                                                  cli):
    example = EXAMPLE
    if content is not None:
        example = tmp_path / "bad.yaml"
        example.write_text(content)
    done = cli("plan", str(example), *(a for o in overrides for a in ("--set", o)))
    assert done.returncode == 1
    assert words in done.stderr and done.stderr.count("\n") == 1, done.stderr


# The paper's Tables 2 and 3 as published (section 6.1), lambda2 -> (J2, J); not read from the YAML.
PAPER_TABLES = {
    "Table 2": {0: (0.0544, 20.4121), 50: (0.0220, 21.8843), 100: (0.0162, 22.8030),
                200: (0.0107, 23.9423)},
    "Table 3": {0: (0.4586, 20.4121), 5: (0.2716, 22.9218), 10: (0.2117, 24.0679),
                20: (0.1712, 25.2532)},
}
TABLE_EXAMPLES = {"Table 2": "6_1_ftl_deviation.yaml", "Table 3": "6_1_swept_area.yaml"}
PRINTED = 1e-4   # the tables' 4 decimals, with room for the last digit's rounding
ROW = re.compile(r"^\s*(\S+) \|\s+(\S+)\s+(\S+) \|\s+(\S+)\s+(\S+) \|\s+\S+\s+\d+\s+\S+\s+(\w+)$")


def printed_tables(text: str) -> dict[str, dict[float, tuple]]:
    """{'Table 2': {lambda2: (J2 paper, J2 ours, J paper, J ours, status)}, ...} of a
    ``paper-tables`` print-out (also the README's copy of it)."""
    tables, rows = {}, None
    for line in text.splitlines():
        if line.startswith(tuple(PAPER_TABLES)):
            rows = tables[line[:7]] = {}
        elif rows is not None and (match := ROW.match(line)):
            *numbers, status = match.groups()
            lambda2, *values = (float(v) for v in numbers)
            rows[lambda2] = (*values, status)
    return tables


def ours(table: str) -> dict[float, tuple[float, float]]:
    """lambda2 -> (J2, J) of our plans, recomputed with the Python API (cold starts) and checked
    against the independent evaluation of test/objective_reference.py."""
    values, planner = {}, None
    for lambda2 in PAPER_TABLES[table]:
        example = load_example(EXAMPLES_DIR / TABLE_EXAMPLES[table], [f"lambda2={lambda2}"])
        problem, unit, w = example.problem, example.problem.length_unit, example.problem.weights
        planner = planner or Planner(example.robot, example.intervals, share_builds=True)
        result = planner.solve(problem)
        assert result.status == PlanStatus.SUCCEEDED, result.message
        J2 = (independent.swept_area(result, unit) if table == "Table 3" else
              independent.ftl_deviation(result, example.robot, problem.reference_controls, unit,
                                        problem.distance_smoothing))
        J = (w.lambda0 * independent.position_penalty(result, problem.target_position, unit)
             + lambda2 * J2 + w.lambda3 * independent.rate_regularisation(result, unit))
        assert (result.J2, result.objective) == pytest.approx((J2, J), rel=1e-9)
        values[lambda2] = (J2, J)
    return values


def test_paper_tables_prints_the_papers_values_next_to_ours_recomputed_and_the_readme_agrees(
        cli, monkeypatch):
    """The paper columns are the published values; ours are the J2 ((13) resp. (15)) and J of the
    plans, recomputed here; the README's copy of the print-out shows the same numbers. (The verb's
    Planner shares the builds of the recomputation: the same NLPs, built once.)"""
    recomputed = {table: ours(table) for table in PAPER_TABLES}
    monkeypatch.setattr(ocp_cli, "Planner", functools.partial(Planner, share_builds=True))
    done = cli("paper-tables")
    assert done.returncode == 0, done.stderr
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    printed, quoted = printed_tables(done.stdout), printed_tables(readme)
    assert set(printed) == set(quoted) == set(PAPER_TABLES)
    for table, paper in PAPER_TABLES.items():
        for rows in (printed[table], quoted[table]):
            assert set(rows) == set(paper), (table, sorted(rows))
            for lambda2, (J2_paper, J2_ours, J_paper, J_ours, status) in rows.items():
                assert (J2_paper, J_paper) == paper[lambda2], (table, lambda2)
                assert (J2_ours, J_ours) == pytest.approx(recomputed[table][lambda2], abs=PRINTED), \
                    (table, lambda2)
                assert status == "SUCCEEDED", (table, lambda2)
