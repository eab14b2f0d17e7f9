"""planner_node's declared parameters (one table: declarations, ``--help``, and the ranges that
the PlanRequest fields standing for a parameter are checked against), the checks of a
PlanRequest that need no node state, and the PlanRequests of the topics that take their weights,
modes and limits from the parameters (target_pose, target_path).

Units: SI (m, rad, s); the objective's weights refer to ``length_unit``.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Vector3
from nav_msgs.msg import Path
from std_msgs.msg import Header

from ctcr_planner.msg import PlanRequest
from ctcr_planner.ocp import InvalidProblem, OrientationMode, TerminalMode, VolumeMeasure
from ctcr_planner.ocp.problem import NAVIGATION_DISTANCE_SMOOTHING

from .common import DEFAULT_ROBOT_FILE, ParamSpec, check_range
from .plan_messages import z_axis

WEIGHT_RANGE = (0.0, 1e6)
MAX_INTERVALS = 200
VOLUME_MEASURES = {"ftl_deviation": VolumeMeasure.FTL_DEVIATION, "swept_area": VolumeMeasure.SWEPT_AREA}
ORIENTATION_MODES = {"none": OrientationMode.NONE, "tangent": OrientationMode.TANGENT,
                     "full": OrientationMode.FULL}
TERMINAL_MODES = {"constraint": TerminalMode.CONSTRAINT, "penalty": TerminalMode.PENALTY}

PARAMETERS = (
    ParamSpec("robot_file", DEFAULT_ROBOT_FILE,
              "robot YAML: absolute, relative to the working directory or to "
              "share/ctcr_planner/config", read_only=True),
    ParamSpec("frame_id", "ctcr_base", "robot base frame: targets must be given in it, outputs use it"),
    ParamSpec("lambda0", 400.0, "weight of the final tip penalty M1, eqs. (10)/(11)", WEIGHT_RANGE),
    ParamSpec("lambda1", 400.0, "weight of path tracking J1, eq. (12) (target_path requests only)",
              WEIGHT_RANGE),
    ParamSpec("lambda2", 50.0, "weight of the working volume J2, eqs. (13)-(15)", WEIGHT_RANGE),
    ParamSpec("lambda3", 5.0, "weight of the rate regularisation J3", WEIGHT_RANGE),
    ParamSpec("lambda_orientation", 0.0,
              "lambda of (10)-(12): orientation versus position (tangent/full modes, path tangents)",
              WEIGHT_RANGE),
    ParamSpec("volume_measure", "ftl_deviation", "working-volume measure J2",
              choices=tuple(VOLUME_MEASURES)),
    ParamSpec("orientation_mode", "none",
              "tip orientation target of target_pose/target_path: none, tangent (z axis), full",
              choices=tuple(ORIENTATION_MODES)),
    ParamSpec("intervals", 10, "number m of pseudo-time intervals", (1, MAX_INTERVALS)),
    ParamSpec("time_limit", 3.0, "wall-clock limit of a request [s] (inverse kinematics, solves "
              "and fallbacks)", (0.01, 3600.0)),
    ParamSpec("state_timeout", 2.0,
              "how long a request waits for the first joint_states before it is rejected [s]",
              (0.0, 60.0)),
    ParamSpec("state_max_age", 1.0,
              "a joint state received longer ago [s] is not used (its driver stopped or restarts): "
              "a request waits for a newer one as for the first; 0: any age", (0.0, 3600.0)),
    ParamSpec("trajectory_duration", 5.0,
              "duration of the published trajectory: time_from_start = t * duration [s]",
              (0.01, 3600.0)),
    ParamSpec("compiled_nlp", False,
              "the NLP's node blocks compiled to C (PlannerOptions.compiled; falls back to CasADi's "
              "VM without a C compiler): faster solves, but the first start per tube count compiles "
              "for 8 s-2 min (then cached on disk for every robot)"),
    ParamSpec("streaming", False,
              "streaming replanning of target_pose (teleoperation, moving targets): a new target "
              "waits for the running solve instead of preempting it (the latest queued wins); "
              "each plan is warm-started from the previous one and starts where the robot will "
              "be streaming_lookahead after its solve started"),
    ParamSpec("streaming_intervals", 2, "m of a streamed plan", (1, MAX_INTERVALS)),
    ParamSpec("streaming_time_limit", 0.2, "wall-clock limit of a streamed plan [s]",
              (0.01, 3600.0)),
    ParamSpec("streaming_lookahead", 0.2,
              "a streamed trajectory starts (header.stamp) this long after its solve started [s], "
              "from the state predicted then", (0.0, 10.0)),
    ParamSpec("reference_controls", [],
              "follow-the-leader reference y_FTL = [L (m), theta (rad)] of J2 (13); empty: per "
              "request, the follow-the-leader configuration that reaches the target"),
    ParamSpec("length_unit", 0.1,
              "length [m] in which the objective and the weights are evaluated (paper: 0.1 m)",
              (1e-6, 1e3)),
    ParamSpec("distance_smoothing", NAVIGATION_DISTANCE_SMOOTHING,
              "eps of the smoothed FTL distance of J2 (13), in length_unit (1e-4: the paper's "
              "section 6.1; 1e-2: robust solves from any start, bench/reach.py)", (1e-8, 1.0)),
    ParamSpec("terminal_mode", "constraint",
              "how the target enters: constraint (reach it within the tolerances) or penalty "
              "(the paper's M1, eqs. (10)/(11))", choices=tuple(TERMINAL_MODES)),
    ParamSpec("position_tolerance", 0.001,
              "tip error [m] allowed at t = 1 (the reach constraint; beyond it a plan is "
              "UNREACHABLE)", (1e-9, 10.0)),
    ParamSpec("orientation_tolerance", float(np.radians(1.0)),
              "tip tangent/orientation angle [rad] allowed at t = 1 by the reach constraint",
              (1e-6, 3.14)),
    ParamSpec("clearance", 0.001, "clearance [m] of the robot's surface from the obstacles of the "
              "latest obstacles set (issue 21)", (0.0, 0.1)),
)

# PlanRequest fields that stand for the parameter of the same name (0: the parameter's value):
# a request's non-zero value must be in the parameter's range (PARAMETERS: one source of ranges).
PARAMETER_FIELDS = ("intervals", "time_limit", "length_unit", "position_tolerance",
                    "orientation_tolerance", "distance_smoothing", "clearance")


def check_request_fields(request: PlanRequest, frame: str) -> None:
    """The checks of a PlanRequest that need no node state beyond ``frame``: every path pose in
    ``frame`` (or without one), the PARAMETER_FIELDS in their parameters' ranges; raises
    InvalidProblem naming the field."""
    for index, stamped in enumerate(request.path.poses):
        if stamped.header.frame_id not in ("", frame):
            raise InvalidProblem(f"path pose {index}: frame {stamped.header.frame_id!r} is not "
                                 f"{frame!r}")
    for name in PARAMETER_FIELDS:
        value = getattr(request, name)
        reason = value and check_range(PARAMETERS, name, value)
        if reason:
            raise InvalidProblem(f"{reason} (0: the planner's parameter)")


def request_from_parameters(parameter, header: Header, target_pose) -> PlanRequest:
    """A PlanRequest with the parameters' weights, mode and limits (``parameter(name)``: a value)
    for the tip target ``target_pose`` (geometry_msgs/Pose); raises InvalidProblem for a bad
    orientation."""
    p = parameter
    mode = ORIENTATION_MODES[p("orientation_mode")]
    request = PlanRequest(
        header=header, target_position=target_pose.position, orientation_mode=int(mode),
        target_orientation=target_pose.orientation,
        lambda0=p("lambda0"), lambda1=0.0, lambda2=p("lambda2"), lambda3=p("lambda3"),
        lambda_orientation=p("lambda_orientation"),
        volume_measure=int(VOLUME_MEASURES[p("volume_measure")]),
        intervals=p("intervals"), length_unit=p("length_unit"),
        position_tolerance=p("position_tolerance"), time_limit=p("time_limit"))
    if mode == OrientationMode.TANGENT:
        tangent = z_axis("target orientation", target_pose.orientation)
        request.target_tangent = Vector3(x=tangent[0], y=tangent[1], z=tangent[2])
    return request


def streamed_request(parameter, header: Header, target_pose) -> PlanRequest:
    """The PlanRequest of a target_pose in streaming mode: m and the time limit of streaming."""
    request = request_from_parameters(parameter, header, target_pose)
    request.intervals = parameter("streaming_intervals")
    request.time_limit = parameter("streaming_time_limit")
    return request


def path_request(parameter, msg: Path) -> PlanRequest:
    """The PlanRequest of a target_path message: the last pose is the target, lambda1 applies."""
    if not msg.poses:
        raise InvalidProblem("target_path: the path is empty (at least one pose is needed)")
    request = request_from_parameters(parameter, msg.header, msg.poses[-1].pose)
    request.path = msg
    request.path_has_tangents = request.lambda_orientation > 0
    request.lambda1 = parameter("lambda1")
    return request
