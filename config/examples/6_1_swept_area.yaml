# Paper section 6.1, minimum working volume with the swept area J2 of (15).
# Same problem as 6_1_ftl_deviation.yaml (units of 0.1 m, paper order [theta, L]), other J2.
robot: ../robots/table1.yaml
length_unit: 0.1
controls_order: theta_L
intervals: 10
initial_controls: [0.5, 3.64, 3.84, 0.4, 0.6, 0.5]
target_position: [-0.4, 0.0, 1.0]
volume_measure: swept_area
weights: {lambda0: 400, lambda1: 0, lambda2: 5, lambda3: 5, lambda: 0}
position_tolerance: 0.1
variants: {lambda2: [0, 5, 10, 20]}
paper_table:
  caption: "Table 3: effect of lambda2 on the swept area J2 (15) and the objective J"
  columns: [lambda2, J2, J]
  rows: [[0, 0.4586, 20.4121], [5, 0.2716, 22.9218], [10, 0.2117, 24.0679], [20, 0.1712, 25.2532]]
