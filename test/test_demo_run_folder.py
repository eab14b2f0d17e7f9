"""The main job's run folder (ctcr_planner.demo.run_folder)."""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path

import pytest
import yaml

from ctcr_planner.demo.errors import DemoError
from ctcr_planner.demo.run_folder import RunFolder, default_run_dir, message_to_dict


def test_the_default_folder_is_named_by_utc_time_and_example():
    now = datetime(2024, 5, 6, 7, 8, 9, tzinfo=timezone.utc)
    assert default_run_dir("6_1_ftl_deviation", now) == Path("runs/20240506T070809Z-6_1_ftl_deviation")


def test_a_folder_is_created_with_its_logs_and_a_non_empty_one_is_refused(tmp_path):
    folder = RunFolder.create(tmp_path / "a" / "run", "x")
    assert folder.path.is_absolute() and (folder.path / "logs").is_dir()
    assert folder.bag == folder.path / "bag" and not folder.bag.exists()   # the recorder's
    assert folder.log_file("sim_node") == folder.path / "logs" / "sim_node.log"
    (tmp_path / "empty").mkdir()
    assert RunFolder.create(tmp_path / "empty", "x").path == tmp_path / "empty"
    with pytest.raises(DemoError, match="exists and is not empty"):
        RunFolder.create(tmp_path / "a" / "run", "x")
    (tmp_path / "file").write_text("")
    with pytest.raises(DemoError, match="exists and is not empty"):
        RunFolder.create(tmp_path / "file", "x")


def test_node_parameters_are_a_ros2_parameter_file(tmp_path):
    folder = RunFolder.create(tmp_path / "run", "x")
    path = folder.write_parameters("sim_node", {"frame_id": "base", "initial_controls": [0.5, 1.0]})
    assert path == folder.path / "sim_node.params.yaml"
    assert yaml.safe_load(path.read_text()) == {
        "/**": {"ros__parameters": {"frame_id": "base", "initial_controls": [0.5, 1.0]}}}


def plan_result():
    from ctcr_planner.msg import ControlPoint, PlanResult

    msg = PlanResult(request_id="demo-1", status=PlanResult.STATUS_SUCCEEDED, message="ok",
                     objective=0.25, m1=1e-8, j1=0.0, j2=float("nan"), j3=3.5, iterations=12,
                     solve_time=0.5, tip_position_error=1e-4, tip_tangent_error=float("inf"))
    msg.points = [ControlPoint(t=0.0, segment_lengths=[0.1, 0.2, 0.3], rotations=[0.0, 1.0, 2.0])]
    msg.final_tip_position.x = 0.125
    return msg


def test_results_are_the_message_field_by_field_and_the_summary(tmp_path):
    folder = RunFolder.create(tmp_path / "run", "x")
    msg = plan_result()
    summary = folder.write_results(msg, example="6_1", status="SUCCEEDED", execution_time=None,
                                   time_to_result=2.0, length_unit=0.1,
                                   target_position=[0.0, 0.1, 0.2], ros_domain_id=7)
    text = (folder.path / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text        # strict JSON
    assert json.loads(text) == summary
    assert list(summary) == ["example", "status", "message", "request_id", "objective", "m1", "j1",
                             "j2", "j3", "tip_position_error", "tip_tangent_error", "stability_margin",
                             "iterations",
                             "solve_time", "execution_time", "time_to_result", "length_unit",
                             "target_position", "ros_domain_id", "run_folder", "bag"]
    assert summary["j2"] is None and summary["tip_tangent_error"] is None
    assert summary["objective"] == 0.25 and summary["iterations"] == 12
    assert (summary["run_folder"], summary["bag"]) == (str(folder.path), str(folder.bag))
    plan = json.loads((folder.path / "plan_result.json").read_text())
    assert plan == message_to_dict(msg)
    assert plan["final_tip_position"] == {"x": 0.125, "y": 0.0, "z": 0.0}
    (point,) = plan["points"]
    assert (point["t"], point["segment_lengths"], point["rotations"]) == (
        0.0, [0.1, 0.2, 0.3], [0.0, 1.0, 2.0])
    assert plan["header"]["stamp"] == {"sec": 0, "nanosec": 0}


def test_message_to_dict_turns_non_finite_floats_and_numpy_values_into_json_data():
    import numpy as np

    assert message_to_dict(np.float64(1.5)) == 1.5 and type(message_to_dict(np.int32(2))) is int
    assert message_to_dict(np.array([1.0, math.nan])) == [1.0, None]
    assert message_to_dict(b"\x01\x02") == [1, 2]
    assert message_to_dict("text") == "text"
