"""pip front-end of the ctcr_planner ROS 2 package.

colcon builds this repository through CMakeLists.txt (package.xml: ament_cmake). For the pip path,
``pip install --no-build-isolation .`` runs the very same CMake project (rosidl interfaces, Python
code, ``lib/ctcr_planner/`` launchers, ``share/ctcr_planner/``, ament index) into a staging prefix
and ships that whole tree relative to the venv prefix, which is the ROS install prefix of the
``ros-jazzy-*`` wheels. So ``ros2 run ctcr_planner planner_node`` resolves the same way after
either build, and ``pip uninstall ctcr-planner`` removes everything.

``--no-build-isolation`` is required: CMake needs ament_cmake, rosidl and numpy from the venv.
"""

import os
import runpy
import subprocess
import sys
import sysconfig
from pathlib import Path

from setuptools import setup
from setuptools.command.build import build

ROOT = Path(__file__).resolve().parent
# The one list of node executables (CMakeLists.txt writes the ros2 run launchers from it too).
ROS2_RUN = runpy.run_path(str(ROOT / "ctcr_planner" / "ros2_run.py"))
NODE_SCRIPTS = [f"{ROS2_RUN['console_script_name'](exe)} = {module}:main"
                for exe, module in ROS2_RUN["NODE_MODULES"].items()]


def run_cmake(build_dir: Path, stage: Path) -> None:
    """Configure, build and install the CMake project into ``stage``."""
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("CMAKE_PREFIX_PATH", sys.prefix)
    env["PATH"] = os.pathsep.join([sysconfig.get_path("scripts"), env.get("PATH", "")])
    configure = [
        "cmake", "-S", str(ROOT), "-B", str(build_dir),
        f"-DCMAKE_INSTALL_PREFIX={stage}",
        f"-DPython3_EXECUTABLE={sys.executable}",
        "-DBUILD_TESTING=OFF",
    ]
    for command in (configure,
                    ["cmake", "--build", str(build_dir), "-j", str(os.cpu_count() or 1)],
                    ["cmake", "--install", str(build_dir)]):
        subprocess.run(command, check=True, env=env)


def staged_data_files(stage: Path) -> list[tuple[str, list[str]]]:
    """Every staged file as a setuptools data_files entry relative to the install prefix."""
    grouped: dict[str, list[str]] = {}
    for path in sorted(p for p in stage.rglob("*") if p.is_file()):
        relative_dir = path.parent.relative_to(stage).as_posix()
        grouped.setdefault(relative_dir, []).append(str(path))
    return sorted(grouped.items())


class BuildWithCMake(build):
    """``build`` that first installs the CMake project into a staging prefix."""

    def run(self):
        build_temp = Path(self.build_temp).resolve()
        stage = build_temp / "stage"
        run_cmake(build_temp / "cmake", stage)
        self.distribution.data_files = staged_data_files(stage)
        super().run()


setup(
    name="ctcr-planner",
    version="0.1.0",
    description="Optimal-control motion planning for concentric tube continuum robots (ROS 2 Jazzy)",
    license="Apache-2.0",
    python_requires=">=3.11",
    packages=[],  # the staged tree carries the Python package, interfaces included
    cmdclass={"build": BuildWithCMake},
    entry_points={
        "console_scripts": [
            "ctcr-planner = ctcr_planner.__main__:main",
            *NODE_SCRIPTS,
        ],
    },
    zip_safe=False,
)
