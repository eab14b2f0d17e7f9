"""What `ros2 run` and `ros2 pkg` would resolve, without ros2cli (not on PyPI).

Repeats Jazzy's ros2run lookup: ament index prefix of the package, then a walk of
``<prefix>/lib/<package>`` (dot-dirs pruned) for executable files named like the executable.
"""

import os
from pathlib import Path

from ament_index_python.packages import get_package_prefix

PACKAGE = "ctcr_planner"
EXECUTABLES = ("planner_node", "sim_node", "recorder_node", "replay_node")


def ros2_run_candidates(package: str, executable: str) -> list[Path]:
    """Every file ``ros2 run <package> <executable>`` would consider (it needs exactly one)."""
    base = Path(get_package_prefix(package)) / "lib" / package
    hits = []
    for directory, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for name in sorted(filenames):
            path = Path(directory) / name
            if name == executable and os.access(path, os.X_OK):
                hits.append(path)
    return hits


def ros2_run_executable(package: str, executable: str) -> Path:
    hits = ros2_run_candidates(package, executable)
    if len(hits) != 1:
        raise LookupError(f"ros2 run would find {[str(h) for h in hits]} for {executable!r} "
                          f"under {get_package_prefix(package)}/lib/{package}")
    return hits[0]
