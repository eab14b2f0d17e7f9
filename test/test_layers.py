"""The package's layers hold: model < ocp < bag < nodes < demo (doc/ARCHITECTURE.md).

Every module of ``ctcr_planner/`` is parsed (ast, no import) and each of its imports of the
package, at module level or inside a function (a lazy import is a dependency too), must go to its
own layer or one below. The generated interfaces (``ctcr_planner.msg``/``.srv``) are ROS types:
they belong with bag, so model and ocp cannot use them. A new top-level module or package must be
given a layer here.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "ctcr_planner"
LAYERS = ("model", "ocp", "bag", "nodes", "demo")
# The first component below ctcr_planner -> its layer.
LAYER_OF = {
    "": "model",            # ctcr_planner/__init__.py
    "config": "model",      # where the shipped config is found; used from model up
    "ros2_run": "model",    # the launchers' ament lookup; imports nothing of the package
    "model": "model",
    "ocp": "ocp",
    "bag": "bag",
    "msg": "bag", "srv": "bag", "action": "bag",   # rosidl-generated interfaces (installed, not in the source)
    "nodes": "nodes",
    "demo": "demo",
    "__main__": "demo",     # python -m ctcr_planner: registers every layer's verbs
}


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path, root: Path) -> list[tuple[int, list[str]]]:
    """(line, modules) of every import statement of the package in ``path``; for ``from P import
    n`` the modules are P and P.n (n may be a submodule)."""
    name = module_name(path, root)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, [alias.name]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module
            found.append((node.lineno, [target, *(f"{target}.{a.name}" for a in node.names)]))
    inside = lambda m: m == root.name or m.startswith(root.name + ".")   # noqa: E731
    return [(line, [m for m in modules if inside(m)]) for line, modules in found
            if inside(modules[0])]


def layer(module: str) -> str | None:
    parts = module.split(".")[1:]
    return LAYER_OF.get(parts[0] if parts else "")


def violations(root: Path) -> list[str]:
    """``file:line: importer (layer) imports module (layer)`` for every import statement that
    runs upwards (its first such module), and for every module without a layer."""
    found = []
    for path in sorted(root.rglob("*.py")):
        importer = module_name(path, root)
        own = layer(importer)
        if own is None:
            found.append(f"{path.relative_to(root.parent)}: {importer} has no layer (LAYER_OF)")
            continue
        for line, modules in imported_modules(path, root):
            for module in modules:
                theirs = layer(module)
                if theirs is None or LAYERS.index(theirs) > LAYERS.index(own):
                    found.append(f"{path.relative_to(root.parent)}:{line}: {importer} ({own}) "
                                 f"imports {module} ({theirs or 'no layer'})")
                    break
    return found


def test_no_module_imports_from_a_layer_above_its_own():
    assert PACKAGE_DIR.is_dir()
    assert violations(PACKAGE_DIR) == []


def test_every_top_level_module_has_a_layer():
    names = {p.stem for p in PACKAGE_DIR.glob("*.py")} | {p.name for p in PACKAGE_DIR.iterdir()
                                                         if (p / "__init__.py").is_file()}
    assert names - {"__init__"} <= set(LAYER_OF), sorted(names - set(LAYER_OF))


def plant(root: Path, relative: str, text: str) -> None:
    path = root / relative
    path.parent.mkdir(parents=True, exist_ok=True)
    for parent in path.relative_to(root).parents:
        (root / parent / "__init__.py").touch()
    path.write_text(text)


@pytest.mark.parametrize("relative, text, reported", [
    ("bag/plots.py", "def f():\n    from ctcr_planner.nodes.plan_messages import rotation_z_axis\n",
     "bag/plots.py:2: ctcr_planner.bag.plots (bag) imports ctcr_planner.nodes.plan_messages (nodes)"),
    ("bag/cli.py", "from ..nodes import replay_node\n",
     "bag/cli.py:1: ctcr_planner.bag.cli (bag) imports ctcr_planner.nodes (nodes)"),
    ("model/x.py", "import ctcr_planner.ocp.grid\n",
     "model/x.py:1: ctcr_planner.model.x (model) imports ctcr_planner.ocp.grid (ocp)"),
    ("ocp/x.py", "from ctcr_planner.msg import PlanResult\n",
     "ocp/x.py:1: ctcr_planner.ocp.x (ocp) imports ctcr_planner.msg (bag)"),
    ("nodes/x.py", "from ctcr_planner import demo\n",
     "nodes/x.py:1: ctcr_planner.nodes.x (nodes) imports ctcr_planner.demo (demo)"),
    ("tools.py", "import os\n", "tools.py: ctcr_planner.tools has no layer (LAYER_OF)"),
])
def test_a_planted_upward_import_is_reported(tmp_path, relative, text, reported):
    root = tmp_path / "ctcr_planner"
    plant(root, "model/robot.py", "import numpy\nfrom . import joints\n")
    plant(root, "nodes/ok.py", "from ctcr_planner.bag.reader import Bag\nfrom ..ocp import x\n")
    assert violations(root) == []
    plant(root, relative, text)
    assert violations(root) == ["ctcr_planner/" + reported]
