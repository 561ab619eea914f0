# Deployment time, latch speed and simulated motorization margin of the paper's n = 4 array
# against the CCL pretension, with pretension-dependent pulley bearing friction:
# each pulley bearing resists with mu * r_bearing * (T+ + T-), so the friction grows with T0
# while too little T0 lets the strands go slack (tension-only law). Each point is one
# flexible deployment to the latch of hinge 1.
#   ccl-opt run studies/friction_vs_pretension.yaml    ->  results/friction_vs_pretension/
name: friction_vs_pretension
kind: sweep
description: >-
  Paper's n = 4 array, cable 3e4 N/m, bearings mu = 0.003 on 4 mm shafts at every pulley, hinge
  friction 2 mN*m: deployment time, latch speed and ECSS-style motorization margin (simulated,
  min over the deployment) over pretension 10..400 N.
study:
  kind: simulate
  array:
    paper: {n: 4}
    cable: {stiffness: 3e4 N/m, pretension: 100 N}
    friction: {bearing_friction: 0.003, bearing_radius: 4 mm, hinge_torque: 0.002 N*m, width: 1e-3 rad/s}
  cable_law: tension_only
  stop: latch1
  max_async: 2.5 deg
  criteria: [latch]
  history_rows: 400
axes:
  - path: array.cable.pretension
    values: {start: 10 N, stop: 400 N, num: 14}
mode: grid
metrics: [t_deploy_s, latch_speed_hinge1_rad_s, mos_sim_min, W_friction_J, max_strand_tension_N, slack]
