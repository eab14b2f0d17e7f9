"""Spin a node until SIGINT/SIGTERM, context shutdown, or a done condition.

Inside :func:`stop_signals` the stop signals only set a flag, which the spin loop checks between
callbacks: a callback (a chunk being written) is never cut short, a node under construction is
finished first (and then destroyed properly: a recorder that is stopped while it starts still
finishes its bag), and the context is still valid while the caller finishes its work.
Use with ``rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)``.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.executors import ExternalShutdownException

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_signals() -> Iterator[threading.Event]:
    """While inside, SIGINT and SIGTERM set the yielded Event instead of interrupting; the previous
    handlers come back on exit."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def spin_until_stopped(node, stop: threading.Event, done: Callable[[], bool] = lambda: False,
                       period: float = 0.1) -> str:
    """Spin ``node`` until ``stop`` is set (returns ``'signal'``), the context is shut down
    (``'shutdown'``) or ``done()`` holds (``'done'``)."""
    try:
        while not stop.is_set():
            if done():
                return "done"
            if not rclpy.ok(context=node.context):
                return "shutdown"
            rclpy.spin_once(node, timeout_sec=period)
        return "signal"
    except ExternalShutdownException:
        return "shutdown"
