# A user's own wing, sized with the default options: a yoke and four panels (the outer one
# longer and heavier), perfect latch locks at every hinge, pulley-bearing friction, pulleys
# of at most 60 mm radius. The panel hinges lock before the root hinge, so the NLP's
# deployment has to see the lock impacts that its verification sees.
#   ccl-opt run studies/size_locked_wing.yaml    ->  results/size_locked_wing/
name: size_locked_wing
kind: size
description: >-
  The nominal CCL design of a 5-body wing with perfect locks at every hinge, bearing
  friction and pulleys of at most 60 mm radius, 2.5 deg limit, verified by re-simulation.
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
