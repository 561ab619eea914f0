# A user's own wing (studies/size_locked_wing.yaml: a yoke and four panels, perfect latch
# locks, bearing friction, pulleys of at most 60 mm radius) sized robustly under the
# flagship's 1-sigma tolerances (mass 3 %, inertia 5 %, springs 10 %, cable stiffness 10 %,
# pretension 10 %; normal, truncated at 3 sigma) for P(any failure) <= 0.27 %, accepted by
# an independent Monte Carlo.
#   ccl-opt validate studies/robust_locked_wing.yaml   # its estimated run time
#   ccl-opt run studies/robust_locked_wing.yaml        ->  results/robust_locked_wing/
name: robust_locked_wing
kind: size
description: >-
  The robust CCL design of a 5-body wing with perfect locks at every hinge, bearing friction
  and pulleys of at most 60 mm radius, 2.5 deg limit, 1-sigma tolerances, P(any failure)
  <= 0.27 % accepted by an independent Monte Carlo.
array:
  n: 5
  yoke:  {mass: 2.1 kg, inertia: 0.08 kg*m^2, length: 700 mm, com: 380 mm}
  panel: {mass: 9.8 kg, inertia: 1.21 kg*m^2, length: 1100 mm, com: 550 mm}
  overrides:
    - {body: 5, mass: 11.76 kg, inertia: 2.028 kg*m^2, length: 1300 mm, com: 650 mm}
  root_hinge:  {spring: 3.0 N*mm/deg, residual_torque: 0.09 N*m}
  panel_hinge: {spring: 1.5 N*mm/deg, residual_torque: 0.09 N*m}
  root_pulley:  {diameter: 90 mm}
  panel_pulley: {diameter: 45 mm}
  cable: {stiffness: {eq50: 2.5 deg}, pretension: ideal}   # the warm start's reference
  friction: {bearing_friction: 0.004, bearing_radius: 5 mm}
  latch: {lock: true}
max_async: 2.5 deg
max_radius: 60 mm
tolerances:
  mass: 3 %
  inertia: 5 %
  spring: 10 %
  cable_stiffness: 10 %
  pretension: 10 %
distribution: normal
truncate_sigma: 3
max_failure_probability: 0.27 %
history_rows: 800
workers: 2
