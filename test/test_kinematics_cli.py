"""``python -m ctcr_planner fk CONFIGS.json [--robot ROBOT.yaml]``: in process (the ``cli``
fixture) for the outputs and errors; through a subprocess for what only a process shows (the exit
status of a closed pipe, one error's status and stderr, the installed console script)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ctcr_planner.model import load_robot, shared_model

ROOT = Path(__file__).resolve().parents[1]


def configs_file(tmp_path, configs) -> str:
    path = tmp_path / "configs.json"
    path.write_text(configs if isinstance(configs, str) else json.dumps(configs))
    return str(path)


def test_fk_prints_tip_pose_and_backbone(tmp_path, cli):
    configs = [{"L": [0.04, 0.06, 0.05], "theta": [0.5, 3.64, 3.84]},
               {"L": [0.05, 0.0, 0.03], "theta": [0.0, 1.0, -2.0]}]
    proc = cli("fk", configs_file(tmp_path, configs))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    model = shared_model(load_robot(ROOT / "config" / "robots" / "table1.yaml"))
    assert len(out) == 2
    for c, o in zip(configs, out):
        b = model.solve(c["L"] + c["theta"])
        assert np.allclose(o["tip_position"], b.tip_position, atol=1e-12)
        assert np.allclose(o["tip_quaternion"], b.tip_quaternion, atol=1e-12)
        assert np.allclose(o["tip_tangent"], b.tip_tangent, atol=1e-12)
        assert o["stability_margin"] == pytest.approx(b.stability_margin, abs=1e-12)
        assert 0 < o["stability_margin"] <= 1
        assert list(o)[:2] == ["tip_position", "stability_margin"]
        assert np.allclose(o["backbone"]["s"], b.s) and np.allclose(o["backbone"]["r"], b.r)
        assert np.allclose(o["backbone"]["r"][-1], o["tip_position"], atol=1e-15)


def test_fk_output_closed_early_by_the_reader_is_quiet(tmp_path):
    """``fk ... | head -1``: no BrokenPipe traceback, the exit status of a SIGPIPE stop (141)."""
    path = tmp_path / "configs.json"
    path.write_text(json.dumps([{"L": [0.04, 0.06, 0.05], "theta": [0.5, 3.64, 3.84]}] * 200))
    proc = subprocess.Popen([sys.executable, "-m", "ctcr_planner", "fk", str(path)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.read(20).startswith(b'[{"tip_position"')   # ~1 MB follow: more than a pipe holds
    proc.stdout.close()
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and stderr == ""


def test_fk_reports_the_stable_equilibrium_of_the_high_curvature_robot(tmp_path, cli):
    """Inside its snapping band (relative rotation pi, overlap 0.12 m) the fk verb prints a stable
    equilibrium with its positive margin, not the straight-opposed one (margin -0.72)."""
    robot = ROOT / "config" / "robots" / "high_curvature.yaml"
    proc = cli("fk", configs_file(tmp_path, [{"L": [0.05, 0.12], "theta": [0.0, np.pi]}]),
               "--robot", str(robot))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)[0]
    assert out["stability_margin"] > 0.5
    assert min(b.stability_margin for b in shared_model(load_robot(robot)).equilibria(
        [0.05, 0.12, 0.0, np.pi])) < -0.7


def test_fk_with_other_robot(tmp_path, cli):
    proc = cli("fk", configs_file(tmp_path, [{"L": [0.05, 0.04], "theta": [0.1, 0.2]}]),
               "--robot", str(ROOT / "config" / "robots" / "two_tubes.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)[0]["tip_position"]) == 3


@pytest.mark.parametrize("configs, message", [
    ([{"L": [0.04, 0.06], "theta": [0.5, 3.64, 3.84]}], "needs 3 values"),
    ('[{"L": [0.04, NaN, 0.05], "theta": [0.5, 3.64, 3.84]}]', "non-finite"),
    ([{"L": [0.04, -0.06, 0.05], "theta": [0.5, 3.64, 3.84]}], "negative segment lengths"),
    ("not json", "error"),
    ({"L": [0.04, 0.06, 0.05]}, "JSON list"),
])
def test_fk_errors_go_to_stderr_without_traceback(tmp_path, configs, message, cli):
    proc = cli("fk", configs_file(tmp_path, configs))
    assert proc.returncode == 1
    assert message in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stdout == ""


def test_fk_missing_robot_file_is_one_line_on_stderr_and_status_1_of_the_process(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ctcr_planner", "fk", configs_file(tmp_path, []),
                           "--robot", str(tmp_path / "nope.yaml")],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stdout == ""
    assert "nope.yaml" in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr


def test_installed_console_script_finds_the_shipped_robot_outside_the_repository(tmp_path):
    """``ctcr-planner fk`` without --robot, run from a directory that is not the repository: the
    default robot comes from the installed share/ctcr_planner/config, not from site-packages."""
    script = Path(sys.prefix) / "bin" / "ctcr-planner"
    assert script.is_file(), f"{script}: console script not installed (source scripts/env.sh)"
    path = tmp_path / "configs.json"
    path.write_text(json.dumps([{"L": [0.04, 0.06, 0.05], "theta": [0.5, 3.64, 3.84]}]))
    proc = subprocess.run([str(script), "fk", str(path)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)) == 1
