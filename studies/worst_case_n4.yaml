# A worst-case design for the paper's n = 4 array: every limit (no slack, |async| <= 2.5
# deg, latch) at every point of the tolerance box of the flagship's tolerances (each
# factor within 1 -+ 3 x its 1-sigma tolerance), by scenario refinement with an
# adversarial search from the 0.27 % robust design, then checked on 20,000 fresh uniform
# samples of the box and its 36 axis extremes. summary.csv puts its sum T0 beside the
# probabilistic design it started from: the price of certainty.
#   ccl-opt run studies/worst_case_n4.yaml    ->  results/worst_case_n4/
name: worst_case_n4
kind: size
description: >-
  Worst-case sizing of the paper's n = 4 array, 2.5 deg, over the tolerance box
  (mass 3 %, inertia 5 %, spring 10 %, cable stiffness 10 %, pretension 10 %, 1 sigma,
  truncated at 3 sigma), beside the 0.27 % robust design.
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
worst_case: true
workers: 2
history_rows: 400
