# The sizing NLP on the unequal-panel array of studies/unequal_panels.yaml (outer panel 1.5x
# longer): minimum total pretension such that every CCL stays within 2.5 deg and taut over the
# flexible deployment; k, T0 and the pulley scale free per CCL; pulleys at most 60 mm radius.
#   ccl-opt run studies/size_unequal_panels.yaml    ->  results/size_unequal_panels/
name: size_unequal_panels
kind: size
description: >-
  The NLP's CCL design for the unequal-panel array (outer panel 1.5x longer), 2.5 deg limit,
  pulley radius <= 60 mm, verified by re-simulation.
array:
  n: 4
  yoke:  {mass: 1.46 kg, inertia: 0.05 kg*m^2, length: 660 mm, com: 420 mm}
  panel: {mass: 11.95 kg, inertia: 1.45 kg*m^2, length: 1260 mm, com: 630 mm}
  overrides:
    - {body: 4, mass: 17.925 kg, inertia: 4.894 kg*m^2, length: 1890 mm, com: 945 mm}
  root_hinge:  {spring: 2.7 N*mm/deg, residual_torque: 0.081 N*m}
  panel_hinge: {spring: 1.35 N*mm/deg, residual_torque: 0.081 N*m}
  root_pulley:  {diameter: 100 mm}
  panel_pulley: {diameter: 50 mm}
  cable: {stiffness: {eq50: 2.5 deg}, pretension: ideal}   # the warm start's reference
max_async: 2.5 deg
stiffness: free
pretension: free
pulley: free
max_radius: 60 mm
stiffness_bounds: [1e3 N/m, 1e7 N/m]
