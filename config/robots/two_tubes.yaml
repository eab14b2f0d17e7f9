# Test robot: Table 1's tubes 1 and 2.
# SI units: K11, K33 in N m^2, precurvature in 1/m, max_length in m.
# Tube 1 (innermost, longest) first. K33 = K11 / 1.3.
# outer_radius [m]: the tubes' outer radii as in table1.yaml.
name: two_tubes
tubes:
  - K11: 0.01
    K33: 0.007692307692307692
    precurvature: [5.0, 0.0, 0.0]
    max_length: 0.33
    outer_radius: 0.0008
  - K11: 0.012
    K33: 0.00923076923076923
    precurvature: [8.0, 0.0, 0.0]
    max_length: 0.22
    outer_radius: 0.00095
