"""The main job: ``python -m ctcr_planner demo`` runs the whole system on a paper example.

It starts ``sim_node``, ``planner_node`` and ``recorder_node`` as separate processes through their
``ros2 run`` launchers (the ament-index lookup of :mod:`ctcr_planner.ros2_run`), each in its own
session, on a private ROS domain with localhost discovery (one without other nodes on this machine:
probed before the start and checked again before the request); sends the example's PlanRequest
(paper 6.1 by default) once the recorder has subscribed to every topic; shows the solver progress
(``plan_progress``) and the execution progress (``execution_status``); prints a summary of the
received PlanResult; once the recorder reports (``/recorder/status``) at least the messages the
demo received on each of its topics, stops the nodes (the recorder last, with SIGINT, so the bag
is finished) and writes the plots of the bag. Everything lands in one run folder::

    runs/<UTC time>-<example>/
        bag/bag_0.mcap, bag/metadata.yaml   rosbag2-compatible MCAP (all topics)
        plan_result.json                    the received PlanResult message, field by field
        summary.json                        the summary table's values
        *.png                               the plots of ``python -m ctcr_planner plot``
        logs/<node>.log                     stdout/stderr of each node
        <node>.params.yaml                  the parameters each node was started with

No process is left behind, also on SIGINT/SIGTERM/SIGHUP at any stage: signals only set a flag
that every wait loop checks; the ``finally`` block stops the children by process group (SIGINT,
planner and simulator first, the recorder last; SIGKILL after a timeout, which a second Ctrl-C
shortens), and the children get SIGTERM should this process die (PDEATHSIG).
Exit status: 0 on success, 1 on failure (a plan status other than SUCCEEDED included), 130/143 when
interrupted.

Modules: :mod:`.cli` (the verb, the example with the options applied), :mod:`.run` (the stages of
one run), :mod:`.supervisor` (child processes, stop sequence, signals), :mod:`.domain` (the ROS
domain, discovery, readiness), :mod:`.topics` (the demo node's endpoints), :mod:`.console`
(progress lines, summary table), :mod:`.run_folder`, :mod:`.errors`. This package keeps the public
entry points (``add_demo_parser``, ``run_demo``, ``main``) and the helpers the tests and benches use.
"""

from .cli import (DEFAULT_EXAMPLE, add_demo_parser, example_overrides, load_demo_example, main,
                  plan_status, resolve_example, run_demo)
from .domain import FASTDDS_PROFILES_VARIABLE, localhost_discovery, reserve_random_domain
from .errors import DemoError, Interrupted
from .run import FRAME_ID, Demo
from .topics import unrecorded_topics

__all__ = ["DEFAULT_EXAMPLE", "FASTDDS_PROFILES_VARIABLE", "FRAME_ID", "Demo", "DemoError",
           "Interrupted", "add_demo_parser", "example_overrides", "load_demo_example",
           "localhost_discovery", "main", "plan_status", "reserve_random_domain", "resolve_example",
           "run_demo", "unrecorded_topics"]
