"""`colcon build` of the repository as a workspace package, plain and with --symlink-install.

colcon (from PyPI, in the venv) types the package by package.xml (ament_cmake) and builds it through
CMakeLists.txt; the install tree, once `install/setup.bash` is sourced, must import the interfaces
and hold the `ros2 run` launchers.

The workspace of each mode lives in the environment (``<venv>/colcon-test/<checkout>/<mode>``)
and is built the way a developer rebuilds one: its ``build/`` is kept, so CMake redoes only what
the sources changed (a first build takes 20-45 s, an unchanged rebuild 1-4 s; a kept build/ that
no longer builds is removed and built once from scratch), while ``install/``
and ``log/`` are removed first, so every file the test inspects was installed by this run. A lock
keeps concurrent test runs out of each other's workspace.
"""

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ctcr_planner.ros2_run import EXECUTABLES

REPO = Path(__file__).resolve().parents[1]
# s: a colcon build takes 60-120 s on 2 quiet cores; a clean-clone CI run under a load of 8-16
# took over 300 s (a hang, not slowness, is what this guards against)
COLCON_TIMEOUT = 540

CHECK_INSTALL = textwrap.dedent("""
    import sys
    from pathlib import Path
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    import ctcr_planner.msg as msg
    from ctcr_planner.msg import PlanRequest, PlanResult
    from ctcr_planner.srv import ComputePlan
    from ctcr_planner.action import Plan
    import rclpy
    from rclpy.action import ActionServer
    rclpy.init()
    node = rclpy.create_node("colcon_check")
    node.create_publisher(PlanResult, "plan_result", 1)  # loads the typesupport libraries
    ActionServer(node, Plan, "plan", lambda goal: Plan.Result()).destroy()
    assert Plan.Goal().request.__class__ is PlanRequest
    node.destroy_node()
    rclpy.shutdown()
    print(get_package_prefix("ctcr_planner"))
    print(Path(msg.__file__).resolve())
    print(get_package_share_directory("ctcr_planner"))
""")


def colcon_build(workspace: Path, *extra: str) -> subprocess.CompletedProcess:
    colcon = shutil.which("colcon", path=str(Path(sys.prefix) / "bin")) or shutil.which("colcon")
    assert colcon, "colcon is not installed"
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)  # the venv is the ROS prefix
    return subprocess.run(
        [colcon, "--log-base", str(workspace / "log"), "build", "--base-paths", str(REPO),
         "--build-base", str(workspace / "build"), "--install-base", str(workspace / "install"),
         *extra, "--cmake-args", "-DBUILD_TESTING=OFF"],
        cwd=workspace, env=env, capture_output=True, text=True,
        timeout=COLCON_TIMEOUT)


def run_in_sourced_install(workspace: Path, script: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    command = f'source "{workspace}/install/setup.bash" && exec "{sys.executable}" -c "$0"'
    return subprocess.run(["bash", "-c", command, script], cwd=workspace, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def workspace(request):
    """The mode's persistent colcon workspace for this checkout (CMake caches name the source
    directory), locked, with install/ and log/ removed."""
    checkout = hashlib.sha256(str(REPO).encode()).hexdigest()[:12]
    path = Path(sys.prefix) / "colcon-test" / checkout / request.node.callspec.id
    path.mkdir(parents=True, exist_ok=True)
    with open(path / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        for stale in ("install", "log"):
            shutil.rmtree(path / stale, ignore_errors=True)
        yield path


@pytest.mark.parametrize("mode", [[], ["--symlink-install"]], ids=["plain", "symlink-install"])
def test_colcon_build_installs_importable_interfaces(workspace, mode):
    incremental = (workspace / "build").exists()
    build = colcon_build(workspace, *mode)
    if build.returncode != 0 and incremental:
        # A kept build/ can be left broken (a build killed half-way, a manual build with the other
        # mode): like a developer, rebuild once from a clean build/; a real failure fails again.
        print("incremental colcon build failed, rebuilding from scratch:\n" + build.stdout[-2000:])
        shutil.rmtree(workspace / "build")
        build = colcon_build(workspace, *mode)
    assert build.returncode == 0, build.stdout[-4000:] + build.stderr[-2000:]
    install = workspace / "install" / "ctcr_planner"
    for executable in EXECUTABLES:
        launcher = install / "lib" / "ctcr_planner" / executable
        assert os.access(launcher, os.X_OK), f"{launcher} is not executable"
    checked = run_in_sourced_install(workspace, CHECK_INSTALL)
    assert checked.returncode == 0, checked.stderr[-3000:]
    prefix, msg_file, share = checked.stdout.split()
    assert Path(prefix) == install
    assert Path(msg_file).is_relative_to(workspace), msg_file
    assert (Path(share) / "package.xml").is_file()
    if mode:  # --symlink-install: the installed Python sources are links into the repository
        installed_init = next((install / "lib").glob("python3*/site-packages/ctcr_planner/__init__.py"))
        assert installed_init.resolve() == (REPO / "ctcr_planner" / "__init__.py").resolve()
