"""Resolve ``ros2 run <package> <executable>`` without ros2cli (which is not on PyPI).

The same lookup as Jazzy's ros2run: the package's prefix from the ament index
(``AMENT_PREFIX_PATH``), then a walk of ``<prefix>/lib/<package>`` with dot-dirs pruned, keeping
executable files named like the executable; exactly one must match. The main job starts the nodes
through this, and the tests use it to prove the installed layout is what ``ros2 run`` finds.

:data:`NODE_MODULES` is the one list of the package's executables: CMakeLists.txt reads it
(``python ctcr_planner/ros2_run.py --cmake-list``) to write the ``lib/ctcr_planner/`` launchers,
and setup.py derives the console scripts (``ctcr-<name>``) from it. No import of the package or of
ROS at module level, so both can run this file from the source tree.
"""

import os
import sys
from pathlib import Path

PACKAGE = "ctcr_planner"
NODE_MODULES = {   # executable -> module whose main() it runs
    "planner_node": "ctcr_planner.nodes.planner_node",
    "planner_lifecycle_node": "ctcr_planner.nodes.planner_lifecycle_node",
    "sim_node": "ctcr_planner.nodes.sim_node",
    "recorder_node": "ctcr_planner.nodes.recorder_node",
    "replay_node": "ctcr_planner.nodes.replay_node",
}
EXECUTABLES = tuple(NODE_MODULES)


def console_script_name(executable: str) -> str:
    """The pip console script of a node executable: ``planner_node`` -> ``ctcr-planner-node``."""
    return "ctcr-" + executable.replace("_", "-")


def cmake_list() -> str:
    """:data:`NODE_MODULES` as a CMake list of ``executable=module`` entries."""
    return ";".join(f"{exe}={module}" for exe, module in NODE_MODULES.items())


def ros2_run_candidates(package: str, executable: str) -> list[Path]:
    """Every file ``ros2 run <package> <executable>`` would consider (it needs exactly one)."""
    from ament_index_python.packages import get_package_prefix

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
    """The one executable ``ros2 run`` would start; LookupError (naming the hits) otherwise."""
    from ament_index_python.packages import get_package_prefix

    hits = ros2_run_candidates(package, executable)
    if len(hits) != 1:
        raise LookupError(f"ros2 run would find {[str(h) for h in hits]} for {executable!r} "
                          f"under {get_package_prefix(package)}/lib/{package}")
    return hits[0]


def add_own_prefix(launcher: str) -> None:
    """Put the install prefix of ``launcher`` (``<prefix>/lib/<package>/<executable>``, its path
    as started: a ``--symlink-install`` link is not followed) on ``AMENT_PREFIX_PATH`` if it is
    not there, last: a launcher started without a sourced environment still finds its package's
    share files and the interfaces installed with it (the venv's ROS)."""
    prefix = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(launcher))))
    marker = Path(prefix, "share", "ament_index", "resource_index", "packages", PACKAGE)
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if marker.is_file() and prefix not in paths:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([*paths, prefix])


if __name__ == "__main__":   # CMakeLists.txt: the launchers to write
    if sys.argv[1:] != ["--cmake-list"]:
        sys.exit("usage: ros2_run.py --cmake-list")
    print(cmake_list())
