"""The main job's terminal output: stage messages, one updating progress line, the summary table.

The formatting functions are pure (they return text); :class:`Console` writes it.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path


class Console:
    """Stage messages and one updating progress line (plain lines when stdout is not a TTY).

    Output errors (a closed pipe: ``demo | head``) are swallowed, so they never cut the shutdown short.
    """

    def __init__(self, stream=None):
        self.stream = stream or sys.stdout
        try:
            self.tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False
        self._line_open = False
        self._last_plain = None

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            pass

    def say(self, text: str) -> None:
        self.print(f"[demo] {text}")

    def progress(self, text: str, key=None) -> None:
        """Show ``text`` as the progress line; without a TTY print it when ``key`` changes."""
        if self.tty:
            self._write("\r\x1b[K" + text)
            self._line_open = True
        elif key is None or key != self._last_plain:
            self._last_plain = key
            self._write(text + "\n")

    def end_line(self) -> None:
        if self._line_open:
            self._write("\n")
            self._line_open = False
        self._last_plain = None

    def print(self, text: str = "") -> None:
        self.end_line()
        self._write(text + "\n")


def progress_bar(fraction: float, width: int = 30) -> str:
    fraction = min(max(fraction, 0.0), 1.0)
    filled = int(round(fraction * width))
    return "[" + "#" * filled + "-" * (width - filled) + "]"


def solver_progress_line(progress) -> str:
    """The progress line of one PlanProgress message."""
    return (f"solving  iteration {progress.iteration:4d}  objective {progress.objective:12.6g}  "
            f"violation {progress.constraint_violation:9.2e}  {progress.elapsed:6.2f} s")


def execution_progress_line(fraction: float, duration: float) -> str:
    """The progress line of the execution at ``fraction`` of a ``duration`` s trajectory."""
    return (f"executing {progress_bar(fraction)} {fraction * 100:5.1f} %"
            f"  {fraction * duration:5.2f} / {duration:g} s")


def fmt(value) -> str:
    """The summary's number format (also what the tests compare with the PlanResult)."""
    if value is None:
        return "nan"
    if isinstance(value, int):
        return str(value)
    return f"{value:.6g}"


def summary_rows(result, status_name: str, execution_time, time_to_result: float,
                 length_unit: float, run_dir: Path,
                 executed_clearance: float | None = None) -> list[tuple[str, str, str]]:
    """(label, value, note) rows of the summary of a PlanResult message; with obstacles (a
    finite min_clearance) also the plan's and the execution's smallest clearance."""
    unit_text = "m" if length_unit == 1.0 else f"{length_unit:g} m"
    tangent = result.tip_tangent_error
    return [
        ("status", status_name, result.message),
        ("objective J", fmt(result.objective), f"length unit {unit_text}"),
        ("  M1 final tip", fmt(result.m1), "eq. (10)/(11)"),
        ("  J1 path", fmt(result.j1), "eq. (12)"),
        ("  J2 volume", fmt(result.j2), "eq. (13)-(15)"),
        ("  J3 rates", fmt(result.j3), "integral |v|^2"),
        ("tip position error", fmt(result.tip_position_error),
         f"m ({result.tip_position_error * 1e3:.3g} mm)"),
        ("tip tangent error", fmt(tangent), f"rad ({math.degrees(tangent):.3g} deg)"),
        ("stability margin", fmt(result.stability_margin),
         "lowest min det G of the plan (1 uncoupled, 0 fold)"),
        *([("min clearance", fmt(result.min_clearance),
            f"m to the obstacles (plan); executed: "
            f"{'-' if executed_clearance is None else fmt(executed_clearance)} m")]
          if math.isfinite(result.min_clearance) else []),
        ("iterations", fmt(int(result.iterations)), ""),
        ("solve time", fmt(result.solve_time), "s (IPOPT)"),
        ("request to result", f"{time_to_result:.3g}", "s (wall clock: set-up, solve, checks)"),
        ("execution time", "-" if execution_time is None else fmt(execution_time),
         "s" if execution_time is not None else "not executed"),
        ("run folder", str(run_dir), ""),
    ]


def summary_table(title: str, rows: list[tuple[str, str, str]]) -> list[str]:
    """The summary's lines: a blank line, the title, and the rows between two rules (the value
    column as wide as the widest value but the last row's, the run folder)."""
    width = max(len(r[0]) for r in rows)
    value_width = max(len(r[1]) for r in rows[:-1])
    rule = "-" * (width + value_width + 30)
    lines = ["", title, rule]
    lines += [f"{label:<{width}}  {value:<{value_width}}  {note}".rstrip()
              for label, value, note in rows]
    return [*lines, rule]
