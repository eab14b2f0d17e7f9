"""The plan and paper-tables verbs: in process (the ``cli`` fixture), and the installed console
script as a process (sourced and not)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_paper_tables_prints_both_tables_next_to_the_paper(cli):
    done = cli("paper-tables")
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "Table 2" in out and "Table 3" in out
    for paper_value in ("20.4121", "23.9423", "0.0107", "25.2532", "0.1712"):
        assert paper_value in out
    assert out.count("SUCCEEDED") == 8
