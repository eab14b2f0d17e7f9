"""The main job's process supervisor (ctcr_planner.demo.supervisor) with dummy children."""

from __future__ import annotations

import os
import signal
import sys
import time

import pytest

from ctcr_planner.demo.errors import DemoError, Interrupted
from ctcr_planner.demo.supervisor import (Child, StopSignals, check_running, process_group_members,
                                          stop_children)

# A child that says it is ready (its handlers set), then sleeps; 'ignore' makes it deaf to SIGINT.
SLEEPER = ("import signal, sys, time\n"
           "if sys.argv[1] == 'ignore': signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
           "print('ready', flush=True)\n"
           "time.sleep(60)\n")


def start(tmp_path, name: str, argv: list[str]) -> Child:
    child = Child(name, argv, tmp_path / f"{name}.log")
    child.start(dict(os.environ))
    return child


def start_sleeper(tmp_path, name: str, mode: str = "plain") -> Child:
    child = start(tmp_path, name, [sys.executable, "-c", SLEEPER, mode])
    deadline = time.monotonic() + 30
    while "ready" not in child.log_path.read_text():
        assert time.monotonic() < deadline and child.running(), child.log_tail()
        time.sleep(0.02)
    return child


@pytest.fixture
def said():
    return []


def test_a_child_runs_in_its_own_session_with_its_output_in_its_log(tmp_path, said):
    parent = ("import subprocess, sys, time\n"
              "print('hello', flush=True)\n"
              "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
              "time.sleep(60)\n")
    child = start(tmp_path, "parent", [sys.executable, "-c", parent])
    try:
        deadline = time.monotonic() + 30
        while len(child.alive_members()) < 2:   # the child and its own child, one process group
            assert time.monotonic() < deadline, child.alive_members()
            time.sleep(0.02)
        assert os.getpgid(child.pid) == os.getsid(child.pid) == child.pid
        assert set(process_group_members(child.pid)) == set(child.alive_members())
    finally:
        stop_children([child], 10.0, said.append)
    assert child.alive_members() == [] and not child.running()   # the grandchild too
    assert child.log_path.read_text().splitlines()[0] == "hello"
    assert child.log_tail(lines=1).startswith("    ")   # indented for the error message
    assert said == ["parent stopped (killed by SIGINT), log " + str(child.log_path)]


def test_sigint_stops_a_child_and_reports_its_exit_status(tmp_path, said):
    child = start_sleeper(tmp_path, "polite")
    stop_children([child], 10.0, said.append)
    assert child.process.returncode == -signal.SIGINT   # Python's KeyboardInterrupt exit
    assert said == [f"polite stopped (killed by SIGINT), log {child.log_path}"]


def test_a_child_that_ignores_sigint_is_killed_after_the_timeout(tmp_path, said):
    deaf = start_sleeper(tmp_path, "deaf", "ignore")
    stop_children([deaf], 0.3, said.append)
    assert deaf.process.returncode == -signal.SIGKILL
    assert said[0].startswith("deaf did not stop after ") and said[0].endswith(
        " s: killing its process group")
    assert said[1] == f"deaf stopped (killed by SIGKILL), log {deaf.log_path}"


def test_a_second_stop_signal_shortens_the_wait(tmp_path, said):
    deaf = start_sleeper(tmp_path, "deaf", "ignore")
    stop_children([deaf], 600.0, said.append, hurry=lambda: True, hurry_timeout=0.0)
    assert deaf.process.returncode == -signal.SIGKILL
    assert said[0] == "second stop signal: killing now"
    deaf = start_sleeper(tmp_path, "deaf2", "ignore")
    said.clear()
    stop_children([deaf], 600.0, said.append, hurry=lambda: True, hurry_timeout=0.2)
    assert said[0] == "second stop signal: waiting at most 0.2 s more"
    assert deaf.process.returncode == -signal.SIGKILL


def test_children_that_already_exited_or_never_started_are_not_reported(tmp_path, said):
    done = start(tmp_path, "done", ["true"])
    done.process.wait()
    never = Child("never", ["true"], tmp_path / "never.log")
    stop_children([done, never], 1.0, said.append)
    assert said == [] and never.alive_members() == [] and never.pid is None
    never.signal_group(signal.SIGKILL)   # no process: nothing to do


def test_an_exited_child_is_an_error_with_the_end_of_its_log(tmp_path):
    alive = start_sleeper(tmp_path, "alive")
    failed = start(tmp_path, "failed", ["sh", "-c", "echo 'cannot start: bad parameter'; exit 3"])
    failed.process.wait()
    try:
        with pytest.raises(DemoError, match=r"failed exited with status 3; last lines of .*\n"
                                            r"    cannot start: bad parameter"):
            check_running([alive, failed])
        check_running([alive])
    finally:
        stop_children([alive], 10.0, lambda _text: None)


def test_stop_signals_set_a_flag_and_a_later_one_asks_to_hurry():
    signals = StopSignals()
    before = signal.getsignal(signal.SIGHUP)
    signals.install()
    try:
        signals.check()   # nothing yet
        os.kill(os.getpid(), signal.SIGHUP)
        deadline = time.monotonic() + 5
        while signals.signum is None and time.monotonic() < deadline:
            time.sleep(0.01)
        signals.on_signal(signal.SIGTERM, None)   # the first signal decides
        with pytest.raises(Interrupted) as raised:
            signals.check()
        assert raised.value.signum == signal.SIGHUP and str(raised.value) == "SIGHUP"
        signals.stopping = True
        signals.check()   # stopping: no more Interrupted
        assert not signals.hurry
        signals.on_signal(signal.SIGINT, None)
        assert signals.hurry and signals.signum == signal.SIGHUP
    finally:
        signals.restore()
    assert signal.getsignal(signal.SIGHUP) == before
