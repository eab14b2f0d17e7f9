# Elastic stability (issue 16): turn tube 2 of the snapping high-curvature pair from a relative
# rotation theta_2 - theta_1 = pi - 1 rad to pi + 1 rad at full overlap (l_2 = 0.12 m), i.e. reach
# the tip pose (position and orientation) of y = [0.05 m, 0.12 m, 0, pi + 1].
#
# At this overlap the robot has several equilibria for relative rotations within 0.705 rad of pi
# (config/robots/high_curvature.yaml): turning tube 2 the short way, through pi, the stable branch
# the robot is on ends at pi + 0.705 and it snaps (the tip jumps by 19 cm). Without the guard
# (--set stability_guard=false) the plan takes that short way and one of its nodes sits on the
# unstable straight-opposed equilibrium (margin -0.72): UNSTABLE. With the guard (the default) it
# turns tube 2 the other way round, 2 pi - 2 = 4.28 rad, through the aligned configurations where
# the margin stays 1, and reaches the pose: SUCCEEDED.
#
# Lengths in units of 0.1 m, vectors [L_1, L_2, theta_1, theta_2] (controls_order L_theta).
robot: ../robots/high_curvature.yaml
length_unit: 0.1
intervals: 10
initial_controls: [0.5, 1.2, 0.0, 2.141592653589793]     # theta_2 = pi - 1
# The target is the tip pose (position and orientation) of these controls, theta_2 = pi + 1.
target_controls: [0.5, 1.2, 0.0, 4.141592653589793]
target_position: target_controls_tip
orientation: full
target_quaternion: target_controls_orientation
# The strong orientation weight makes the pose unambiguous: position alone is reached by turning
# the whole robot (theta_1) without passing the snapping band.
weights: {lambda0: 5000, lambda1: 0, lambda2: 0, lambda3: 1, lambda: 1}
position_tolerance: 0.01                                  # 1 mm
stability_guard: true
stability_margin: 0.05
