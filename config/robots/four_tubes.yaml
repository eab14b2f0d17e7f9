# Test robot: Table 1's tubes plus a stiffer, more curved, shorter fourth tube.
# SI units: K11, K33 in N m^2, precurvature in 1/m, max_length in m.
# Tube 1 (innermost, longest) first. K33 = K11 / 1.3.
# outer_radius [m]: the tubes' outer radii as in table1.yaml (tube 4: 2.5 mm outer diameter).
name: four_tubes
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
  - K11: 0.014
    K33: 0.010769230769230769
    precurvature: [10.0, 0.0, 0.0]
    max_length: 0.11
    outer_radius: 0.0011
  - K11: 0.016
    K33: 0.012307692307692308
    precurvature: [12.0, 0.0, 0.0]
    max_length: 0.06
    outer_radius: 0.00125
