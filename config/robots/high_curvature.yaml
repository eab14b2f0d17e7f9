# A high-curvature 2-tube design that snaps (issue 16): Table 1's tube stiffnesses (K33 = K11 / 1.3)
# with precurvatures 15 and 20 1/m about d1. SI units: K11, K33 in N m^2, precurvature in 1/m,
# max_length in m. Tube 1 (innermost, longest) first.
#
# Where it snaps: on the straight-opposed branch (relative rotation pi) the Jacobi criterion gives
# det G(0) = cos(sqrt(c) l_2), c = kappa_1 kappa_2 K11_1 K11_2 / (K11_1 + K11_2) (1/K33_1 + 1/K33_2)
# = 390 1/m^2, so the overlap l_2 = L_2 has a critical length L* = pi / (2 sqrt(c)) = 0.0795 m.
# For l_2 > L* there is a band of relative rotations theta_2 - theta_1 around pi with several
# equilibria, one of them unstable; at l_2 = 0.12 m (max_length) it covers about 22 % of the
# rotations, and turning through it snaps the robot from one stable branch to the other.
# outer_radius [m]: the tubes' outer radii as in table1.yaml.
name: high_curvature
tubes:
  - K11: 0.01
    K33: 0.007692307692307692
    precurvature: [15.0, 0.0, 0.0]
    max_length: 0.2
    outer_radius: 0.0008
  - K11: 0.012
    K33: 0.00923076923076923
    precurvature: [20.0, 0.0, 0.0]
    max_length: 0.12
    outer_radius: 0.00095
