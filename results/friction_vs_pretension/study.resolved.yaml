name: friction_vs_pretension
kind: sweep
description: 'Paper''s n = 4 array, cable 3e4 N/m, bearings mu = 0.003 on 4 mm shafts
  at every pulley, hinge friction 2 mN*m: deployment time, latch speed and ECSS-style
  motorization margin (simulated, min over the deployment) over pretension 10..400
  N.'
out: results/friction_vs_pretension
study:
  max_async: 2.5 deg
  allowable_load: null
  dt: null
  scheme: null
  rtol: 0.0001
  t_max: 600.0 s
  cable_law: tension_only
  stop: latch1
  kind: simulate
  array:
    pulley_scale: 1.0
    rhda: null
    friction:
      bearing_friction: 0.003
      bearing_radius: 0.004 m
      hinge_torque: 0.002 N*m
      width: 0.001 rad/s
    latch: null
    paper:
      n: 4
    overrides: []
    cable:
      stiffness: 30000.0 N/m
      pretension: 100.0 N
      damping: 0.0 N*s/m
  criteria:
  - latch
  history_rows: 400
axes:
- path: array.cable.pretension
  values:
    start: 10 N
    stop: 400 N
    num: 14
    spacing: linear
  label: null
mode: grid
metrics:
- t_deploy_s
- latch_speed_hinge1_rad_s
- mos_sim_min
- W_friction_J
- max_strand_tension_N
- slack
execution:
  scheduler: null
  workers: null
  chunk_size: null
