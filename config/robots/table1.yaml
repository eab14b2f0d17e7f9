# The paper's Table 1 robot (ICINCO 2022), 10^4 N mm^2 = 1e-2 N m^2, [1/200, 1/125, 1/100] 1/mm.
# SI units: K11, K33 in N m^2, precurvature in 1/m, max_length in m.
# Tube 1 (innermost, longest) first. K33 = K11 / 1.3.
# outer_radius [m]: the paper gives none. Outer diameters 1.6, 1.9 and 2.2 mm are typical of
# Nitinol CTCR tubes and consistent with Table 1's stiffnesses for E = 60 GPa: K11 = E pi (D^4 -
# d^4) / 64 gives inner diameters 1.333, 1.730 and 2.079 mm (walls 0.13, 0.085 and 0.06 mm), each
# tube sliding inside the next with a radial gap of 0.065 and 0.09 mm. Obstacle clearance is
# measured from the surface: the outer radius of the outermost tube present.
name: table1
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
