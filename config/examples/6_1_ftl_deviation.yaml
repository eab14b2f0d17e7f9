# Paper section 6.1, minimum working volume with the FTL deviation measure J2 of (13)-(14).
# Lengths are in the paper's unit of 0.1 m (paper-notes, note 10): L = 40, 60, 50 mm and
# r_tar = (-40, 0, 100) mm; the weights and the reported objective refer to that unit.
# Vectors are in the paper's order [theta_1..theta_3, L_1..L_3] (note 9).
robot: ../robots/table1.yaml
length_unit: 0.1
controls_order: theta_L
intervals: 10
initial_controls: [0.5, 3.64, 3.84, 0.4, 0.6, 0.5]
reference_controls: [0.5, 3.641592653589793, 3.641592653589793, 0.4, 0.6, 0.5]   # 0.5 + pi
target_position: [-0.4, 0.0, 1.0]
volume_measure: ftl_deviation
weights: {lambda0: 400, lambda1: 0, lambda2: 50, lambda3: 5, lambda: 0}
# The target is a penalty (10): with lambda0 = 400 per (0.1 m)^2 the optimum trades ~6-8 mm of tip
# error against J2 and J3, so the tolerance for SUCCEEDED (in length_unit) is 1 cm here.
position_tolerance: 0.1
variants: {lambda2: [0, 50, 100, 200]}
paper_table:
  caption: "Table 2: effect of lambda2 on the deviation term J2 (13) and the objective J"
  columns: [lambda2, J2, J]
  rows: [[0, 0.0544, 20.4121], [50, 0.0220, 21.8843], [100, 0.0162, 22.8030], [200, 0.0107, 23.9423]]
