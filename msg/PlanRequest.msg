# A request to plan a motion of the concentric tube robot by optimal control (paper eq. 17).
# All lengths in metres, angles in radians, expressed in header.frame_id (the robot base frame).

# Working-volume measure J2 (paper section 4).
uint8 VOLUME_FTL_DEVIATION=0   # deviation from the follow-the-leader curve, eqs. (13)-(14)
uint8 VOLUME_SWEPT_AREA=1      # area swept by the backbone, eq. (15)

# What of the tip orientation the final-time penalty M1 targets.
uint8 ORIENTATION_NONE=0       # position only (lambda is ignored)
uint8 ORIENTATION_TANGENT=1    # tip tangent d3 towards target_tangent, eq. (11)
uint8 ORIENTATION_FULL=2       # full tip quaternion target_orientation, eq. (10)

# Caller's identifier, echoed in every PlanProgress and the PlanResult; empty: the planner assigns one.
string request_id
# Frame of all targets; it must be the planner's base frame. stamp: time of the request.
std_msgs/Header header

# Target tip position r_tar at t = 1 [m].
geometry_msgs/Point target_position
# One of ORIENTATION_*.
uint8 orientation_mode
# Target tip tangent n_tar (unit vector), used when orientation_mode == ORIENTATION_TANGENT.
geometry_msgs/Vector3 target_tangent
# Target tip orientation q_tar (unit quaternion), used when orientation_mode == ORIENTATION_FULL.
geometry_msgs/Quaternion target_orientation

# Optional tip path r_path(t) for J1 (eq. 12): poses evenly spaced in pseudo-time over [0, 1]
# (first pose at t = 0, last at t = 1). Empty: no path tracking term.
nav_msgs/Path path
# true: each path pose's orientation z axis is the path tangent n_path(t) of J1's tangent term
# (eq. 12, weighted by lambda_orientation); false: position tracking only (orientations not read).
bool path_has_tangents

# Objective weights (eq. 17 and section 5): J = lambda0*M1 + lambda1*J1 + lambda2*J2 + lambda3*J3.
float64 lambda0                # final tip position/orientation penalty M1, eqs. (10)/(11)
float64 lambda1                # path tracking J1, eq. (12)
float64 lambda2                # working volume J2, eqs. (13)-(15)
float64 lambda3                # rate regularisation J3 = integral of |v|^2
float64 lambda_orientation     # lambda of eqs. (10)-(12): orientation versus position
# One of VOLUME_*.
uint8 volume_measure

# Number m of pseudo-time intervals (section 5); 0: the planner's default.
uint32 intervals
# Initial controls y(0) = [L_1..L_N, theta_1..theta_N] (metres, radians); empty: the robot's current
# joint state.
float64[] initial_controls
# Follow-the-leader reference controls y_FTL for J2 (eq. 13); empty: the planner's configured
# reference, or if it has none, the follow-the-leader configuration that reaches the target
# (derived per request, see the README).
float64[] reference_controls

# Optional path constraint (16): the tip tangent stays within cone_half_angle [rad] of cone_axis
# (unit vector) at every time node. cone_half_angle == 0: no constraint.
geometry_msgs/Vector3 cone_axis
float64 cone_half_angle

# Length [m] in which the objective is evaluated: the weights above and the objective values of the
# PlanResult refer to it (the paper's section 6 uses 0.1 m). 0: the planner's default (its
# length_unit parameter).
float64 length_unit
# Tip position error [m] at t = 1 above which a converged plan is reported as STATUS_UNREACHABLE
# (best reachable plan); 0: the planner's default.
float64 position_tolerance

# Wall-clock limit of the solve [s]; 0: the planner's default.
float64 time_limit

# How the target enters the problem. TERMINAL_CONSTRAINT (reach): |r(1) - r_tar| <=
# position_tolerance and, for a tangent or full target, the tip's angle to it <=
# orientation_tolerance are constraints at t = 1 (the planner starts from inverse-kinematics
# solutions; an unreachable target gets STATUS_UNREACHABLE with the nearest reachable tip).
# TERMINAL_PENALTY: the paper's penalty M1 (10)/(11), weighted by lambda0. 0: the planner's default
# (its terminal_mode parameter).
uint8 TERMINAL_DEFAULT=0
uint8 TERMINAL_PENALTY=1
uint8 TERMINAL_CONSTRAINT=2
uint8 terminal_mode
# Angle [rad] between the tip's and the target's tangent (orientation_mode tangent) or orientation
# (full) allowed at t = 1 by the reach constraint; 0: the planner's default.
float64 orientation_tolerance
# eps of the smoothed distance sqrt(d^2 + eps^2) - eps of J2 (13), in length_unit (1e-4 reproduces
# the paper's section 6.1; larger values make solves from arbitrary starts robust); 0: the
# planner's default.
float64 distance_smoothing
# Clearance [m] the robot's surface (the outer radius of the outermost tube present) keeps from
# every obstacle of the scene at every time node and backbone point; 0: the planner's default
# (its clearance parameter).
float64 clearance
# The scene of this request only (issue 21): if use_request_obstacles, the request is planned
# around `obstacles` (validated like a set on the `obstacles` topic; an empty set: no obstacles)
# instead of the latest set of the `obstacles` topic, which it leaves unchanged.
bool use_request_obstacles
ObstacleSet obstacles
