# Sweep of the maximum cable tension against the pulley scale and the cable stiffness, for
# the paper's n = 4 array. pulley_scale multiplies every pulley (the 2:1 ratio at the root
# stays); the pretension of each CCL is its ideal max |dF_i| = |tau_ii,max|/(2 R_a,i), so it
# falls as 1/scale. Each point is one flexible deployment to latch.
#   ccl-opt run studies/sweep_tension.yaml    ->  results/sweep_tension/
name: sweep_tension
kind: sweep
description: >-
  Max tension, max |dF|, max asynchronous angle and slack margin of the paper's n = 4 array
  over pulley scale 0.5..2 and cable stiffness 1e4..1e6 N/m (log), pretension = ideal max |dF|.
study:
  kind: simulate
  array:
    paper: {n: 4}
    cable: {stiffness: 3e4 N/m, pretension: ideal}
  max_async: 2.5 deg
  criteria: [latch]
  history_rows: 400
axes:
  - path: array.pulley_scale
    values: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0]
  - path: array.cable.stiffness
    values: {start: 1e4 N/m, stop: 1e6 N/m, num: 5, spacing: log}
mode: grid
metrics: [max_tension_N, max_abs_dF_N, max_abs_async_deg, min_slack_margin_N, t_deploy_s]
