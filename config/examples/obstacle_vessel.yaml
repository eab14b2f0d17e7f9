# Navigation among obstacles (issue 21) with a triangle mesh: the motion of obstacle_sphere.yaml
# (a turn of 1.2 rad about the axis from section 6.1's y(0)) with the shipped anatomy-like mesh
# ../meshes/bent_vessel.obj (a solid vessel of radius 4 mm, 20 mm straight, then a 90 degree bend)
# lying across the tip's way: without the scene the plan swings the tip through the vessel. Mesh
# vertices are in mm (scale 0.001 m); its pose (center in units of 0.1 m, orientation x y z w).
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
  - {type: mesh, file: ../meshes/bent_vessel.obj, scale: 0.001, center: [-0.3995, 0.1514, 1.46],
     orientation: [0.0, 0.0, 0.98363, 0.18018]}
