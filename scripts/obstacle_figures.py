"""Write the README's obstacle figures: an example planned without and with its scene, each drawn
with the scene (the plots of a bag, ``ctcr_planner.bag.plots.plot_backbone``).

    .venv/bin/python scripts/obstacle_figures.py [EXAMPLE] [OUT_DIR]

Default: obstacle_sphere into doc/figures (obstacle_sphere_free.png, obstacle_sphere_planned.png);
each title line says the plan's smallest clearance (the planner's post-solve check).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from std_msgs.msg import Header

from ctcr_planner.bag.plots import plot_backbone
from ctcr_planner.model.scene import Scene
from ctcr_planner.nodes.markers import plan_markers
from ctcr_planner.nodes.obstacles import obstacle_markers, obstacle_message
from ctcr_planner.ocp import Planner
from ctcr_planner.ocp.collision import motion_clearance
from ctcr_planner.ocp.examples import find_example, load_example


def main(argv) -> int:
    name = argv[1] if len(argv) > 1 else "obstacle_sphere"
    out = Path(argv[2]) if len(argv) > 2 else Path(__file__).resolve().parents[1] / "doc" / "figures"
    example = load_example(find_example(name))
    scene = example.problem.obstacles
    planner = Planner(example.robot, intervals=example.intervals)
    header = Header(frame_id="ctcr_base")
    message = obstacle_message(scene, header)
    for label, problem in (("free", dataclasses.replace(example.problem, obstacles=Scene())),
                           ("planned", example.problem)):
        result = planner.solve(problem, time_limit=120)
        lowest, _ = motion_clearance(planner.model, scene, result.times, result.controls,
                                     result.backbones)
        markers = plan_markers(header, result.backbones, example.robot.n_tubes,
                               problem.target_position, None)
        path = plot_backbone(markers, example.robot.n_tubes, out / f"{name}_{label}.png",
                             obstacle_markers(message, scene))
        print(f"{path}: {result.status.name}, smallest clearance {1e3 * lowest.value:.2f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
