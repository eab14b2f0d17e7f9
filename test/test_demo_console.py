"""The main job's console (ctcr_planner.demo.console): progress lines and the summary table."""

from __future__ import annotations

import io
from pathlib import Path
from types import SimpleNamespace

from ctcr_planner.demo.console import (Console, execution_progress_line, fmt, progress_bar,
                                       solver_progress_line, summary_rows, summary_table)


class Tty(io.StringIO):
    def isatty(self):
        return True


class Closed:
    def isatty(self):
        return False

    def write(self, text):
        raise BrokenPipeError

    def flush(self):
        raise BrokenPipeError


def result(**fields):
    values = dict(message="converged", objective=0.0123456789, m1=1.5e-7, j1=0.0, j2=2.0,
                  j3=12.25, tip_position_error=0.00042, tip_tangent_error=0.0174533,
                  stability_margin=0.75, iterations=37, solve_time=1.234567, request_id="r",
                  min_clearance=float("inf"))
    values.update(fields)
    return SimpleNamespace(**values)


def test_numbers_have_six_significant_digits_and_integers_stay_integers():
    assert fmt(0.0123456789) == "0.0123457"
    assert fmt(37) == "37"
    assert fmt(None) == "nan"
    assert fmt(float("inf")) == "inf"


def test_the_summary_rows_show_the_result_with_units_and_notes():
    rows = summary_rows(result(), "SUCCEEDED", 1.02, 2.5, 0.1, Path("/runs/x"))
    table = {label.strip(): (value, note) for label, value, note in rows}
    assert table["status"] == ("SUCCEEDED", "converged")
    assert table["objective J"] == ("0.0123457", "length unit 0.1 m")
    assert table["tip position error"] == ("0.00042", "m (0.42 mm)")
    assert table["tip tangent error"][1] == "rad (1 deg)"
    assert table["stability margin"] == ("0.75", "lowest min det G of the plan (1 uncoupled, 0 fold)")
    assert table["iterations"] == ("37", "")
    assert table["execution time"] == ("1.02", "s")
    assert table["run folder"] == ("/runs/x", "")
    not_executed = dict((r[0], r[1:]) for r in summary_rows(result(), "UNREACHABLE", None, 2.5,
                                                             1.0, Path("/r")))
    assert not_executed["execution time"] == ("-", "not executed")
    assert not_executed["objective J"][1] == "length unit m"
    assert "min clearance" not in table   # no obstacles
    among = dict((r[0], r[1:]) for r in summary_rows(result(min_clearance=0.00119), "SUCCEEDED",
                                                     5.0, 2.5, 0.1, Path("/r"), 0.00118))
    assert among["min clearance"] == ("0.00119", "m to the obstacles (plan); executed: 0.00118 m")


def test_the_summary_table_aligns_the_columns_between_two_rules():
    rows = [("status", "SUCCEEDED", "ok"), ("  J1 path", "0.5", ""),
            ("run folder", "/a/very/long/run/folder/path", "")]
    lines = summary_table("summary: x", rows)
    assert lines[:2] == ["", "summary: x"]
    rule = lines[2]
    assert set(rule) == {"-"} and lines[-1] == rule
    assert len(rule) == len("run folder") + len("SUCCEEDED") + 30   # the last value not counted
    assert lines[3] == "status      SUCCEEDED  ok"
    assert lines[4] == "  J1 path   0.5"                           # trailing blanks stripped
    assert lines[5] == "run folder  /a/very/long/run/folder/path"


def test_progress_lines():
    assert progress_bar(0.5, width=4) == "[##--]"
    assert progress_bar(-1) == "[" + "-" * 30 + "]" and progress_bar(2) == "[" + "#" * 30 + "]"
    assert execution_progress_line(0.25, 2.0) == f"executing {progress_bar(0.25)}  25.0 %   0.50 / 2 s"
    progress = SimpleNamespace(iteration=3, objective=1.5, constraint_violation=1e-3, elapsed=0.25)
    assert solver_progress_line(progress) == ("solving  iteration    3  objective          1.5  "
                                              "violation  1.00e-03    0.25 s")


def test_without_a_tty_a_progress_line_is_printed_once_per_key():
    out = io.StringIO()
    console = Console(out)
    for text, key in (("a", 1), ("b", 1), ("c", 2)):
        console.progress(text, key=key)
    console.say("next")
    console.progress("d", key=2)     # a new stage: the key starts over
    assert out.getvalue() == "a\nc\n[demo] next\nd\n"


def test_on_a_tty_the_progress_line_is_rewritten_and_closed_before_other_output():
    out = Tty()
    console = Console(out)
    console.progress("a", key=1)
    console.progress("b", key=1)
    console.say("done")
    assert out.getvalue() == "\r\x1b[Ka\r\x1b[Kb\n[demo] done\n"


def test_a_closed_output_never_raises():
    console = Console(Closed())
    console.say("lost")
    console.progress("lost too")
    console.end_line()
