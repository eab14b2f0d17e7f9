# The outcome of one PlanRequest. Exactly one PlanResult is published per request.
# Lengths in metres, angles in radians, times in seconds.

uint8 STATUS_SUCCEEDED=0          # converged; the tip reaches the target within tolerance
uint8 STATUS_UNREACHABLE=1        # converged, but the target is out of reach: best reachable plan
uint8 STATUS_TIME_LIMIT=2         # the planning time limit was hit; controls are the last iterate
uint8 STATUS_INVALID_REQUEST=3    # rejected before solving (see message); no plan
uint8 STATUS_SOLVER_ERROR=4       # the solver failed or its answer failed verification; no plan
uint8 STATUS_PREEMPTED=5          # cancelled by a newer request; no plan
uint8 STATUS_CANCELLED=6          # stopped on the caller's request (or planner shutdown); no plan
uint8 STATUS_UNSTABLE=7           # converged, but the motion would snap (issue 16): a node or a
                                  # continuation step between nodes leaves the stable branch or its
                                  # stability margin falls below delta / 2 (see message); no plan
uint8 STATUS_COLLISION=8          # no collision-free plan (issue 21): the start configuration
                                  # touches an obstacle, or every plan found comes closer to one than
                                  # half the clearance (see message, min_clearance); no plan

# request_id of the PlanRequest this answers.
string request_id
# frame_id: frame of all positions; stamp: time the result was produced.
std_msgs/Header header
# One of STATUS_*.
uint8 status
# Human-readable explanation of the status.
string message

# Objective J and its terms (eq. 17), evaluated in the request's length_unit (default 1 m).
float64 objective
float64 m1                        # final-time penalty, eqs. (10)/(11)
float64 j1                        # path tracking, eq. (12)
float64 j2                        # working volume, eqs. (13)-(15)
float64 j3                        # rate regularisation

# Tip position error |r(y(1), l_1) - r_tar| at t = 1 [m].
float64 tip_position_error
# Angle between the tip tangent d3 and the target tangent at t = 1 [rad]; 0 when no tangent target.
float64 tip_tangent_error
# Tip position at t = 1 of the plan [m]; for STATUS_UNREACHABLE in the constraint terminal mode the
# nearest reachable tip (tip_position_error is then its distance to r_tar). NaN without a plan.
geometry_msgs/Point final_tip_position

# Elastic stability margin min det G (issue 16; dimensionless: 1 for uncoupled tubes, 0 at a fold,
# < 0 unstable), the minimum over the plan's nodes and the continuation steps between them; NaN
# when no converged plan was checked.
float64 stability_margin

# Smallest clearance [m] between the robot's surface and the obstacles of the `obstacles` topic
# over the plan's motion (its nodes and 10 points per interval), or for STATUS_COLLISION the
# closest one reached; inf without obstacles, NaN when not checked.
float64 min_clearance

# Solver iterations and wall-clock solve time [s].
uint32 iterations
float64 solve_time

# Number of tubes N; every ControlPoint array has N entries.
uint32 n_tubes
# Planned controls y(t_k) and rates v(t_k) at the pseudo-time nodes t_0..t_m.
ControlPoint[] points
