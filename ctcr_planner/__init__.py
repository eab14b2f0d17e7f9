"""ctcr_planner: optimal-control motion planning for concentric tube continuum robots.

After Dhanakoti, Maddocks, Weiser, "Navigation of Concentric Tube Continuum Robots using Optimal
Control", ICINCO 2022. Layers, lowest first (test/test_layers.py): ``model`` (tubes, kinematics,
eqs. 2-7), ``ocp`` (the optimal control problem, eqs. 8-18), ``bag`` (MCAP record and replay),
``nodes`` (rclpy nodes), ``demo`` (the main job).
"""

import pkgutil

# The rosidl-generated ``msg``/``srv`` modules are installed into the same package in the venv's
# site-packages. When the source tree comes first on sys.path (pytest, ``python -m`` from the
# repository root) this makes the installed interfaces visible beside the source modules.
__path__ = pkgutil.extend_path(__path__, __name__)
