name: sweep_tension
kind: sweep
description: Max tension, max |dF|, max asynchronous angle and slack margin of the
  paper's n = 4 array over pulley scale 0.5..2 and cable stiffness 1e4..1e6 N/m (log),
  pretension = ideal max |dF|.
out: results/sweep_tension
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
    friction: null
    latch: null
    paper:
      n: 4
    overrides: []
    cable:
      stiffness: 30000.0 N/m
      pretension: ideal
      damping: 0.0 N*s/m
  criteria:
  - latch
  history_rows: 400
axes:
- path: array.pulley_scale
  values:
  - 0.5
  - 0.75
  - 1.0
  - 1.25
  - 1.5
  - 2.0
  label: null
- path: array.cable.stiffness
  values:
    start: 1e4 N/m
    stop: 1e6 N/m
    num: 5
    spacing: log
  label: null
mode: grid
metrics:
- max_tension_N
- max_abs_dF_N
- max_abs_async_deg
- min_slack_margin_N
- t_deploy_s
execution:
  scheduler: null
  workers: null
  chunk_size: null
