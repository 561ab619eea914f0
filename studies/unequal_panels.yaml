# An array with unequal panels: the outer panel is longer than the inner ones, as in the
# array of Haynie and Kriger that the seed paper cites (its ref. [13]; the paper gives no
# data for it, so the numbers here are illustrative). The paper's yoke, hinges and pulleys;
# the inner panels are the paper's (1.26 m, 11.95 kg); the outer panel (body 4) is 1.5x
# longer with the same mass per length: 1.89 m, 17.925 kg, and an inertia about its mass
# centre scaled as m*L^2: 1.45 * 1.5 * 1.5^2 = 4.894 kg*m^2.
#
# The cable is sized by the paper's rule, on this array: one stiffness for every CCL from
# Eq. 50 on CCL-1 at 2.5 deg, each CCL's pretension its ideal max |dF_i|. The question: does
# the paper's rule, derived for equal panels, still keep every CCL within 2.5 deg and taut?
#   ccl-opt run studies/unequal_panels.yaml    ->  results/unequal_panels/
name: unequal_panels
kind: simulate
description: >-
  Yoke + 3 panels, outer panel 1.5x longer (Haynie-Kriger-like), cable sized by the paper's
  rule (Eq. 50 on CCL-1 at 2.5 deg, T0 = ideal max |dF|), deployed by the flexible model.
array:
  n: 4
  yoke:  {mass: 1.46 kg, inertia: 0.05 kg*m^2, length: 660 mm, com: 420 mm}
  panel: {mass: 11.95 kg, inertia: 1.45 kg*m^2, length: 1260 mm, com: 630 mm}
  overrides:
    - {body: 4, mass: 17.925 kg, inertia: 4.894 kg*m^2, length: 1890 mm, com: 945 mm}
  root_hinge:  {spring: 2.7 N*mm/deg, residual_torque: 0.081 N*m, stowed: 90 deg}
  panel_hinge: {spring: 1.35 N*mm/deg, residual_torque: 0.081 N*m, stowed: 180 deg}
  root_pulley:  {diameter: 100 mm}
  panel_pulley: {diameter: 50 mm}
  cable:
    stiffness: {eq50: 2.5 deg}   # Eq. 50 sized on CCL-1, one k for all CCLs
    pretension: ideal            # T0_i = ideal max |dF_i| of each CCL
max_async: 2.5 deg
criteria: [latch, async, slack]  # the paper's design is meant to meet all three
history_rows: 2000
