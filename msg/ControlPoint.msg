# The robot's controls y and rates v = dy/dt at one pseudo-time node t_k (paper eq. 8).
# Tube k = 1 is the innermost tube; arrays have one entry per tube (N entries).

# Pseudo-time of this node, t_k in [0, 1] (dimensionless).
float64 t
# Segment lengths L_1..L_N [m]: segment S_k holds k tubes (paper section 2).
float64[] segment_lengths
# Tube rotations theta_1..theta_N at the base [rad].
float64[] rotations
# Rates dL_k/dt of the segment lengths [m per unit pseudo-time].
float64[] segment_length_rates
# Rates dtheta_k/dt of the tube rotations [rad per unit pseudo-time].
float64[] rotation_rates
