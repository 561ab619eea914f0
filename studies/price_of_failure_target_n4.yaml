# The price of a failure target: the paper's n = 4 array sized robustly at 10 %, 1 %,
# 0.27 %, 0.1 % and 0.01 % probability of any failure, under the tolerances of the
# flagship (robust_sizing_n4.yaml). Each point is a robust sizing of its own, accepted only
# by its own independent verification Monte Carlo (one-sided 95 % Clopper-Pearson upper
# bound <= the target), of the default size: enough to accept 10 failures at the target
# (167 samples at 10 %, 169,619 at 0.01 %). The points run one after the other, each on
# both cores. sweep_map.png plots sum T0 against the target.
#   ccl-opt run studies/price_of_failure_target_n4.yaml    ->  results/price_of_failure_target_n4/
name: price_of_failure_target_n4
kind: sweep
description: >-
  Robust sizing of the paper's n = 4 array, 2.5 deg, at five failure targets (10 % to
  0.01 %), under 1-sigma tolerances mass 3 %, inertia 5 %, spring 10 %, cable stiffness
  10 %, pretension 10 % (normal, truncated at 3 sigma): sum T0 against the target, each
  design accepted by its own verification.
study:
  kind: size
  array: {paper: {n: 4}}
  max_async: 2.5 deg
  stiffness_bounds: [1e3 N/m, 1e7 N/m]
  pulley_scale_bounds: [0.5, 2.0]
  tolerances:
    mass: 3 %
    inertia: 5 %
    spring: 10 %
    cable_stiffness: 10 %
    pretension: 10 %
  distribution: normal
  truncate_sigma: 3
  max_failure_probability: 0.27 %
  workers: 2
  history_rows: 200
axes:
  - path: max_failure_probability
    values: [10 %, 1 %, 0.27 %, 0.1 %, 0.01 %]
metrics: [sum_T0_N, p_any_upper95, accepted, robust_wall_s]
execution:
  workers: 1
