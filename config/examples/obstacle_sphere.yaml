# Navigation among obstacles (issue 21): the robot turns about its axis by 1.2 rad, from section
# 6.1's y(0), to the tip point that the turn reaches. Without the scene the plan (reach mode) swings
# the tip straight through a sphere of radius 4 mm; with it the robot goes around, keeping 1 mm
# between the sphere and its surface (the outer radius of the outermost tube present).
# Units of 0.1 m, as section 6 (note 10): the sphere's centre is at (-30.6, 11.6, 146.0) mm.
robot: ../robots/table1.yaml
length_unit: 0.1
controls_order: theta_L
intervals: 10
initial_controls: [0.5, 3.64, 3.84, 0.4, 0.6, 0.5]
target_position: [-0.351, -0.097, 1.447]
terminal_mode: constraint
weights: {lambda0: 400, lambda2: 0, lambda3: 5}
position_tolerance: 0.01
clearance: 0.01
time_limit: 30   # [s] the demo's request: going around takes a few solves (planner_node: 3 s)
scene:
  - {type: sphere, center: [-0.306, 0.116, 1.460], radius: 0.04}
