# The paper's Table 1 robot (ICINCO 2022), 10^4 N mm^2 = 1e-2 N m^2, [1/200, 1/125, 1/100] 1/mm.
# SI units: K11, K33 in N m^2, precurvature in 1/m, max_length in m.
# Tube 1 (innermost, longest) first. K33 = K11 / 1.3.
name: table1
tubes:
  - K11: 0.01
    K33: 0.007692307692307692
    precurvature: [5.0, 0.0, 0.0]
    max_length: 0.33
  - K11: 0.012
    K33: 0.00923076923076923
    precurvature: [8.0, 0.0, 0.0]
    max_length: 0.22
  - K11: 0.014
    K33: 0.010769230769230769
    precurvature: [10.0, 0.0, 0.0]
    max_length: 0.11
