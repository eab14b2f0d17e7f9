# Paper section 6.3, changing the tip orientation without changing its position: r_path(t) = r_tar
# = the initial tip, and M1 in the tangent form (11) turns the tip tangent towards n_tar = [0, 0, 1].
# Units of 0.1 m and the paper's order [theta, L] as in section 6.1.
robot: ../robots/table1.yaml
length_unit: 0.1
controls_order: theta_L
intervals: 10
initial_controls: [0.5, 3.64, 3.84, 0.4, 0.6, 0.5]
target_position: initial_tip
orientation: tangent
target_tangent: [0.0, 0.0, 1.0]
path: target
weights: {lambda0: 400, lambda1: 100, lambda2: 0, lambda3: 5, lambda: 1.0}
# The target is a penalty: lambda0 = 400 per (0.1 m)^2 lets the tip drift ~5 mm while it turns,
# so the tolerance for SUCCEEDED (in length_unit) is 1 cm.
position_tolerance: 0.1
