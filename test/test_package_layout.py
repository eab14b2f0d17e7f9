"""The installed package is what `ros2 run` and the ament index resolve.

With the README's set-up that is the pip install into the venv (its prefix is the ROS prefix);
the same checks hold for a sourced colcon install tree.
"""

import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory, get_resource

from ctcr_planner.ros2_run import EXECUTABLES, PACKAGE, ros2_run_executable

REPO = Path(__file__).resolve().parents[1]
SOURCE_INTERFACES = sorted(str(p.relative_to(REPO)) for pattern in ("msg/*.msg", "srv/*.srv",
                                                                          "action/*.action")
                           for p in REPO.glob(pattern))


def test_package_is_in_the_ament_index_where_its_interfaces_are_imported_from():
    import ctcr_planner.msg as msg

    content, prefix = get_resource("packages", PACKAGE)
    assert Path(msg.__file__).resolve().is_relative_to(Path(prefix).resolve()), (msg.__file__, prefix)
    interfaces, _ = get_resource("rosidl_interfaces", PACKAGE)
    assert set(interfaces.split()) >= set(SOURCE_INTERFACES) >= {
        "msg/PlanRequest.msg", "msg/PlanResult.msg", "msg/PlanProgress.msg", "msg/ControlPoint.msg",
        "msg/ExecutionStatus.msg", "msg/RecordingStatus.msg", "srv/ComputePlan.srv",
        "action/Plan.action"}


@pytest.mark.parametrize("relative", ["package.xml", *SOURCE_INTERFACES])
def test_share_files_are_installed_as_in_the_source(relative):
    installed = Path(get_package_share_directory(PACKAGE)) / relative
    assert installed.read_bytes() == (REPO / relative).read_bytes()


def test_config_directory_is_installed():
    share = Path(get_package_share_directory(PACKAGE))
    source_files = sorted(p.relative_to(REPO / "config") for p in (REPO / "config").rglob("*") if p.is_file())
    assert source_files, "config/ is empty"
    for relative in source_files:
        assert (share / "config" / relative).is_file(), f"config/{relative} not installed"


@pytest.mark.parametrize("executable", EXECUTABLES)
def test_ros2_run_finds_exactly_one_launcher(executable):
    path = ros2_run_executable(PACKAGE, executable)
    interpreter = Path(path.read_text().splitlines()[0].removeprefix("#!"))
    assert interpreter.parent == Path(sys.prefix) / "bin", f"{path} runs {interpreter}, not the venv's python"


def test_launchers_console_scripts_and_the_lookup_name_the_same_executables():
    """CMakeLists.txt installs the launchers, setup.py the console scripts, ros2_run.py lists the
    executables: the three must agree (a node added to one place only fails here)."""
    from importlib.metadata import distribution

    from ament_index_python.packages import get_package_prefix

    launchers = {p.name for p in (Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE).iterdir()}
    assert launchers == set(EXECUTABLES)
    scripts = {e.name: e.value for e in distribution(PACKAGE).entry_points
               if e.group == "console_scripts" and e.name != "ctcr-planner"}
    assert scripts == {f"ctcr-{exe.replace('_', '-')}": f"ctcr_planner.nodes.{exe}:main"
                       for exe in EXECUTABLES}


def test_the_environment_drops_an_rmw_implementation_the_venv_lacks():
    """A user's ``export RMW_IMPLEMENTATION=rmw_cyclonedds_cpp`` would make ``import rclpy`` exit
    with status 102: scripts/env.sh says so and unsets it; an installed choice is kept."""
    import os
    import subprocess

    probe = ("source scripts/env.sh && echo \"rmw=${RMW_IMPLEMENTATION:-}\" && python -c "
             "'import rclpy; rclpy.init(); print(rclpy.get_rmw_implementation_identifier())'")
    for chosen, kept in (("rmw_cyclonedds_cpp", ""), ("rmw_fastrtps_cpp", "rmw_fastrtps_cpp")):
        done = subprocess.run(["bash", "-c", probe], cwd=REPO, capture_output=True, text=True,
                              env={**os.environ, "RMW_IMPLEMENTATION": chosen}, timeout=120)
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == [f"rmw={kept}", "rmw_fastrtps_cpp"], done.stdout
        assert (f"RMW_IMPLEMENTATION={chosen} is not installed" in done.stderr) == (not kept)


def test_the_executable_list_is_one_list_of_node_modules_with_a_main():
    """ros2_run.NODE_MODULES is the source: CMakeLists.txt reads it (``--cmake-list``) and setup.py
    derives the console scripts from it; every ``nodes/*_node.py`` is in it."""
    import ast
    import subprocess

    from ctcr_planner.ros2_run import NODE_MODULES

    listed = subprocess.run([sys.executable, str(REPO / "ctcr_planner" / "ros2_run.py"),
                             "--cmake-list"], capture_output=True, text=True, check=True).stdout
    assert dict(entry.split("=") for entry in listed.strip().split(";")) == NODE_MODULES
    assert set(NODE_MODULES) == {p.stem for p in (REPO / "ctcr_planner" / "nodes").glob("*_node.py")}
    for executable, module in NODE_MODULES.items():
        tree = ast.parse((REPO / (module.replace(".", "/") + ".py")).read_text())
        assert "main" in {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}, module
    cmake = (REPO / "CMakeLists.txt").read_text()
    assert "ros2_run.py" in cmake and not any(m in cmake for m in NODE_MODULES.values())
    assert not any(m in (REPO / "setup.py").read_text() for m in NODE_MODULES.values())
