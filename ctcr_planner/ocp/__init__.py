"""The optimal control problem (17) of the paper: grid, objectives (10)-(15), NLP, IPOPT. No ROS.

Python API (SI units; the objective in the request's ``length_unit``)::

    from ctcr_planner.model import load_robot
    from ctcr_planner.ocp import (Planner, PlannerOptions, PlanProblem, PlanResult, PlanStatus,
                                  Weights, OrientationMode, VolumeMeasure, SolveProgress,
                                  TerminalMode)

    planner = Planner(load_robot("config/robots/table1.yaml"), intervals=10)
    problem = PlanProblem(initial_controls=y0, target_position=r_tar,
                          weights=Weights(lambda0=400, lambda2=50, lambda3=5),
                          volume_measure=VolumeMeasure.FTL_DEVIATION, reference_controls=y_ftl,
                          length_unit=0.1)
    result = planner.solve(problem, warm_start=None, callback=None, time_limit=None)
    result.status, result.objective, result.controls          # PlanStatus, J, y(t_k) (m+1, 2N)

    # Reach mode (planner_node's defaults): the target within 1 mm as a constraint, y_FTL derived.
    reach = PlanProblem(initial_controls=y0, target_position=r_tar,
                        weights=Weights(lambda0=400, lambda2=50, lambda3=5), length_unit=0.1,
                        terminal_mode=TerminalMode.CONSTRAINT, position_tolerance=1e-3,
                        distance_smoothing=1e-2)
    planner.solve(reach, time_limit=3.0).final_tip_position

Example files (``config/examples/*.yaml``) are read by :func:`load_example`, which converts their
lengths (given in the file's ``length_unit``) to SI. Modules: ``problem`` (request, validation),
``grid`` (time grid, (18)), ``objectives`` ((10)-(16) as CasADi expressions), ``nlp``
(transcription and exact derivatives), ``planner`` (a solve: warm start, callback, time limit),
``solver`` (IPOPT instances, iteration monitor), ``reach`` (reach mode's starts and fallback),
``verification`` (forward kinematics at every node, stability, status), ``result``, ``examples``
(YAML), ``ik`` (multi-start inverse kinematics of reach mode, ``TerminalMode.CONSTRAINT``;
``planner.inverse_kinematics(problem)``), ``cli`` (``plan``, ``ik``, ``paper-tables``); among
obstacles (``PlanProblem(obstacles=model.scene.Scene([...]), clearance=1e-3)``, status
``PlanStatus.COLLISION``) ``clearance`` (the NLP's rows), ``collision`` (the post-solve check) and
``avoidance`` (selection, refinement, starts).
"""

from .ik import IkSolution, InverseKinematics
from .planner import Planner, PlannerOptions
from .problem import (InvalidProblem, OrientationMode, PlanProblem, TerminalMode, VolumeMeasure,
                      Weights)
from .result import PlanResult, PlanStatus, SolveProgress

__all__ = ["Planner", "PlannerOptions", "PlanProblem", "PlanResult", "PlanStatus", "SolveProgress",
           "Weights", "OrientationMode", "VolumeMeasure", "TerminalMode", "InvalidProblem",
           "InverseKinematics", "IkSolution"]
