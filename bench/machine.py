"""The machine a benchmark ran on, printed by every bench script (the machine changes: never typed)."""

import os
import platform
from pathlib import Path


def machine_line() -> str:
    """'CPU: <model name> x <logical CPUs> (<cores available to this process>), Python x.y'."""
    model = platform.processor() or "unknown CPU"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
                 if line.startswith("model name")]
        model = names[0] if names else model
    available = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"CPU: {model}, {os.cpu_count()} logical CPUs ({available} available), "
            f"Python {platform.python_version()}")
