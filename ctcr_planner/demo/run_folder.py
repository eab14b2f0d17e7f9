"""The run folder: everything one run of the main job leaves behind, in one directory::

    runs/<UTC time>-<example>/
        bag/                      the recorder's bag
        plan_result.json          the received PlanResult message, field by field
        summary.json              the summary table's values
        logs/<node>.log           stdout/stderr of each node
        <node>.params.yaml        the parameters each node was started with
        *.png                     the plots (written by ctcr_planner.bag.plots)
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import yaml

from .errors import DemoError


def default_run_dir(example_name: str, now: datetime | None = None) -> Path:
    """``runs/<UTC time>-<example>`` (relative to the working directory)."""
    stamp = (now or datetime.now(timezone.utc)).strftime("%Y%m%dT%H%M%SZ")
    return Path("runs") / f"{stamp}-{example_name}"


def message_to_dict(msg):
    """A ROS message as plain JSON data, field by field (non-finite floats become None)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: message_to_dict(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, (list, tuple)) or type(msg).__name__ in ("array", "ndarray"):
        return [message_to_dict(item) for item in msg]
    if hasattr(msg, "item") and not isinstance(msg, (str, bool, int, float)):
        msg = msg.item()   # numpy scalar
    if isinstance(msg, float) and not math.isfinite(msg):
        return None
    return msg


SUMMARY_RESULT_FIELDS = ("objective", "m1", "j1", "j2", "j3", "tip_position_error",
                         "tip_tangent_error", "stability_margin", "iterations", "solve_time")


@dataclass
class RunFolder:
    """One run's folder (absolute), created empty with its ``logs/``; see the module docstring."""

    path: Path

    @classmethod
    def create(cls, out: Path | None, example_name: str) -> RunFolder:
        """``out`` (default :func:`default_run_dir`); DemoError if it exists and is not empty."""
        run_dir = (out if out is not None else default_run_dir(example_name)).expanduser().absolute()
        if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
            raise DemoError(f"run folder {run_dir} exists and is not empty")
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "logs").mkdir()
        return cls(run_dir)

    @property
    def bag(self) -> Path:
        return self.path / "bag"

    def log_file(self, node: str) -> Path:
        return self.path / "logs" / f"{node}.log"

    def write_parameters(self, node: str, parameters: dict) -> Path:
        """``<node>.params.yaml``: a ROS 2 parameter file for every node name (``/**``)."""
        path = self.path / f"{node}.params.yaml"
        path.write_text(yaml.safe_dump({"/**": {"ros__parameters": parameters}}, sort_keys=False))
        return path

    def write_results(self, result, **run) -> dict:
        """``plan_result.json`` (the PlanResult message ``result``) and ``summary.json``: the
        result's scalar values, then ``run``'s items (example, status, timing, domain, ...), the
        run folder and the bag. Returns the summary. Non-finite result values are null."""
        plan = message_to_dict(result)
        (self.path / "plan_result.json").write_text(json.dumps(plan, indent=1) + "\n")
        summary = {"example": run.pop("example"), "status": run.pop("status"),
                   "message": result.message, "request_id": result.request_id,
                   **{k: plan[k] for k in SUMMARY_RESULT_FIELDS},
                   **run, "run_folder": str(self.path), "bag": str(self.bag)}
        (self.path / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
        return summary
