"""The process supervisor of the main job: start node processes, notice them exit, stop them.

Each child runs in its own session (pgid = pid) with its output in a log file, and gets SIGTERM
should the demo die (PR_SET_PDEATHSIG). :func:`stop_children` stops whole process groups: SIGINT,
a bounded wait (shortened by a second stop signal), SIGKILL of whatever is left, and reaping.
:class:`StopSignals` turns SIGINT/SIGTERM/SIGHUP into a flag that every wait loop checks.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .errors import DemoError, Interrupted

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
PR_SET_PDEATHSIG = 1

try:   # looked up here, not in the forked child (no dlopen between fork and exec)
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):
    _PRCTL = None


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP only set a flag (no work in a signal handler). The first one is
    the stop signal (:meth:`check` raises :class:`Interrupted` for it); once :attr:`stopping` is
    set, a further one sets :attr:`hurry` (Ctrl-C pressed again: shorten the stop)."""

    def __init__(self):
        self.signum: int | None = None
        self.stopping = False
        self.hurry = False
        self._previous: dict = {}

    def install(self) -> None:
        self._previous = {sig: signal.signal(sig, self.on_signal) for sig in STOP_SIGNALS}

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def on_signal(self, signum, _frame) -> None:
        if self.stopping:
            self.hurry = True   # reported by stop_children (no printing in a signal handler)
            return
        if self.signum is None:
            self.signum = signum

    def check(self) -> None:
        if self.signum is not None and not self.stopping:
            raise Interrupted(self.signum)


def _set_parent_death_signal() -> None:
    """In the child, before exec: SIGTERM when the demo dies (even by SIGKILL)."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)


def process_group_members(pgid: int) -> list[int]:
    """Live pids (zombies excluded) whose process group is ``pgid``, from /proc."""
    members = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()   # after "pid (comm) "
        if fields[0] != "Z" and int(fields[2]) == pgid:
            members.append(int(entry))
    return members


@dataclass
class Child:
    """One node process: its own session (pgid = pid), output in its log file."""

    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen | None = None

    def start(self, env: dict) -> None:
        with open(self.log_path, "ab") as log:
            self.process = subprocess.Popen(
                self.argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=env, start_new_session=True, preexec_fn=_set_parent_death_signal)

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def alive_members(self) -> list[int]:
        """Processes of the child's group still alive (the child itself included)."""
        if self.process is None:
            return []
        self.process.poll()   # reap the leader if it exited
        return process_group_members(self.process.pid)

    def signal_group(self, signum: int) -> None:
        if self.process is None:
            return
        try:
            os.killpg(self.process.pid, signum)
        except (ProcessLookupError, PermissionError):
            pass

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + line for line in text[-lines:])


def check_running(children: list[Child]) -> None:
    """DemoError (with the end of its log) for the first started child that has exited."""
    for child in children:
        if child.process is not None and child.process.poll() is not None:
            raise DemoError(f"{child.name} exited with status {child.process.returncode}; "
                            f"last lines of {child.log_path}:\n{child.log_tail()}")


def stop_children(children: list[Child], timeout: float, say: Callable[[str], None],
                  hurry: Callable[[], bool] = lambda: False, hurry_timeout: float = 0.0) -> None:
    """SIGINT to every child's process group, wait up to ``timeout`` s (at most ``hurry_timeout``
    more once ``hurry()`` turns true: a second Ctrl-C), then SIGKILL whatever is left of the
    groups, and reap. ``say`` reports each step."""
    live = [c for c in children if c.alive_members()]
    for child in live:
        child.signal_group(signal.SIGINT)
    start = time.monotonic()
    deadline = start + timeout
    hurried = False
    while any(c.alive_members() for c in live) and time.monotonic() < deadline:
        if hurry() and not hurried:
            hurried = True
            deadline = min(deadline, time.monotonic() + hurry_timeout)
            say("second stop signal: "
                + (f"waiting at most {hurry_timeout:g} s more" if hurry_timeout else "killing now"))
        time.sleep(0.05)
    for child in live:
        if child.alive_members():
            say(f"{child.name} did not stop after {time.monotonic() - start:.1f} s: "
                "killing its process group")
            child.signal_group(signal.SIGKILL)
    for child in live:
        if child.process is not None:
            try:
                child.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        end = time.monotonic() + 5.0
        while child.alive_members() and time.monotonic() < end:
            child.signal_group(signal.SIGKILL)
            time.sleep(0.05)
        code = child.process.returncode if child.process is not None else None
        if code is not None:
            how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit status {code}"
            say(f"{child.name} stopped ({how})" + ("" if code == 0 else f", log {child.log_path}"))
