name: montecarlo_paper_n4
kind: montecarlo
description: '1000 samples of the paper''s n = 4 array with the paper''s CCL design
  under mass, inertia, spring, cable-stiffness and pretension tolerances: distributions
  of the max tension, max asynchronous angle and deployment time; probabilities of
  slack and of a broken 2.5 deg limit.'
out: results/montecarlo_paper_n4
distribution: normal
truncate_sigma: 3.0
max_async: 2.5 deg
allowable_load: null
dt: null
scheme: null
rtol: 0.0001
t_max: 600.0 s
cable_law: tension_only
stop: latch1
array:
  pulley_scale: 1.0
  rhda: null
  friction: null
  latch: null
  paper:
    n: 4
  overrides: []
  cable:
    stiffness:
      eq50: 2.5 deg
      method: exact
    pretension: ideal
    damping: 0.0 N*s/m
design: null
samples: 1000
seed: 20240601
tolerances:
  mass: 0.03
  inertia: 0.05
  spring: 0.1
  cable_stiffness: 0.1
  pretension: 0.1
max_failure_probability: null
history_rows: 2000
execution:
  scheduler: null
  workers: null
  chunk_size: null
