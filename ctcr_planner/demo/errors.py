"""The main job's two exceptions: a failure to report, and a stop signal."""

from __future__ import annotations

import signal


class DemoError(RuntimeError):
    """A failure of the demo, with the message shown to the user."""


class Interrupted(Exception):
    """A stop signal arrived (SIGINT, SIGTERM or SIGHUP)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
