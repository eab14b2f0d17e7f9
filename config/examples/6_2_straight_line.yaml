# Paper section 6.2, maintaining a fixed tip orientation: the tip follows the straight line from
# its initial point to r_tar = [-0.01, 0.12, 0.78] (units of 0.1 m: (-1, 12, 78) mm, note 10) while
# J1 (12) penalises the angle between the tip tangent and its initial direction n_tar with lambda.
robot: ../robots/table1.yaml
length_unit: 0.1
controls_order: theta_L
intervals: 10
initial_controls: [0.5, 3.64, 3.84, 0.4, 0.6, 0.5]
target_position: [-0.01, 0.12, 0.78]
path: {from: initial_tip, to: target}
path_tangent: initial_tangent
weights: {lambda0: 5, lambda1: 400, lambda2: 0, lambda3: 5, lambda: 1}
position_tolerance: 0.1
variants: {lambda: [0, 1, 10]}
