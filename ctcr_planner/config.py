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
    """``share/ctcr_planner/config`` of the installed package, else the source tree's ``config/``.

    The installed package is looked up in the ament index (``AMENT_PREFIX_PATH``), then in the
    prefix this module is installed in (``<prefix>/lib/pythonX.Y/site-packages/ctcr_planner``),
    so that ``.venv/bin/ctcr-planner`` works from a shell that has not sourced the environment."""
    for candidate in (_ament_index_config(), _own_prefix_config()):
        if candidate is not None and candidate.is_dir():
            return candidate
    return SOURCE_CONFIG_DIR


def _ament_index_config() -> Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE)) / "config"
    except (ImportError, LookupError, OSError, ValueError):   # not installed / no ament index
        return None


def _own_prefix_config() -> Path | None:
    package_dir = Path(__file__).absolute().parent
    if package_dir.parent.name != "site-packages" or len(package_dir.parents) < 4:
        return None                                            # a source tree
    return package_dir.parents[3] / "share" / PACKAGE / "config"


def examples_dir() -> Path:
    """The shipped example problems, ``config/examples``."""
    return config_dir() / "examples"


def default_robot_file() -> Path:
    """The shipped Table 1 robot, ``config/robots/table1.yaml``."""
    return config_dir() / DEFAULT_ROBOT


def fastdds_discovery_profile() -> Path:
    """The Fast DDS participant profile for nodes started together (``config/fastdds_discovery.xml``:
    longer start-up announcements), for ``FASTRTPS_DEFAULT_PROFILES_FILE``."""
    return config_dir() / "fastdds_discovery.xml"
