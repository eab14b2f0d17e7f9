# State of the (simulated) actuator driver executing a JointTrajectory, published on every change
# and periodically while executing.

uint8 STATE_IDLE=0        # no trajectory; holding the current joint state
uint8 STATE_EXECUTING=1   # integrating the commanded rates of the current trajectory
uint8 STATE_SUCCEEDED=2   # the trajectory's last point was reached (every joint within 1e-6 m or rad)
uint8 STATE_REJECTED=3    # the last trajectory was refused (see message); state unchanged
uint8 STATE_ABORTED=4     # not reached (see message): replaced by a newer trajectory before it
                          # finished, ended away from its last point (a clamp, or it did not
                          # start at the current state), or its integration left the finite range

# Time of the status; frame_id: the robot base frame.
std_msgs/Header header
# One of STATE_*.
uint8 state
# Human-readable reason (rejections, clamps, completion).
string message
# Stamp of the JointTrajectory's header that this status refers to (identifies the trajectory).
builtin_interfaces/Time trajectory_stamp
# Fraction of the trajectory's duration executed so far, in [0, 1].
float64 progress
# True when a joint limit of the robot clamped the integrated state during this trajectory.
bool clamped
# Names of the joints that were clamped (empty if none).
string[] clamped_joints
# Elastic stability (issue 16; dimensionless). The sim follows the robot's equilibrium by
# continuation along the joint path; stability_margin is min_s det G of that equilibrium now
# (1 for uncoupled tubes, 0 at a fold, < 0 unstable; NaN if no equilibrium is known).
float64 stability_margin
# The lowest stability_margin of the equilibria followed during this trajectory, at every
# continuation step (not only at the published statuses): how close it came to a fold.
float64 lowest_stability_margin
# Snaps during this trajectory: the stable branch the robot was on ended at a fold and it jumped
# to another stable equilibrium (each also logged as a warning). 0: none.
uint32 snap_count
# The largest tip displacement of those snaps [m]; 0 without snaps.
float64 snap_tip_jump
# Smallest clearance [m] between the robot's surface and the latest `obstacles` set since this
# trajectory started (inf without obstacles).
float64 min_clearance
