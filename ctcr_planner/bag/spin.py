"""Spin a node until SIGINT/SIGTERM, context shutdown, or a done condition.

Signals only set a flag that the spin loop checks between callbacks, so a callback (a chunk being
written) is never cut short, and the context is still valid while the caller finishes its bag.
Use with ``rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)``.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def spin_until_stopped(node, done: Callable[[], bool] = lambda: False,
                       period: float = 0.1) -> str:
    """Spin ``node``; returns why it stopped: ``'signal'``, ``'shutdown'`` or ``'done'``."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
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
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
