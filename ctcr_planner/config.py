"""Where the shipped configuration (``config/``: robots, examples, node parameters) is found.

Installed (pip or colcon), it is ``share/ctcr_planner/config`` of the package's ament prefix; in a
source tree without an installed package, the repository's ``config/``. Every lookup of a shipped
file goes through :func:`config_dir`, never ``Path(__file__).parents[...]`` (which points into
site-packages once installed). No rclpy import: usable from the model and OCP layers.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = "ctcr_planner"
SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"
DEFAULT_ROBOT = Path("robots") / "table1.yaml"


def config_dir() -> Path:
    """``share/ctcr_planner/config`` of the installed package (ament index), else the source
    tree's ``config/``."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = Path(get_package_share_directory(PACKAGE)) / "config"
    except (ImportError, LookupError, OSError, ValueError):   # not installed / no ament index
        return SOURCE_CONFIG_DIR
    return installed if installed.is_dir() else SOURCE_CONFIG_DIR


def examples_dir() -> Path:
    """The shipped example problems, ``config/examples``."""
    return config_dir() / "examples"


def default_robot_file() -> Path:
    """The shipped Table 1 robot, ``config/robots/table1.yaml``."""
    return config_dir() / DEFAULT_ROBOT
