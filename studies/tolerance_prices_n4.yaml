# Which tolerance to buy down: the flagship's robust design of the paper's n = 4 array
# (0.27 %, the tolerances of robust_sizing_n4.yaml), with the attribution of its
# verification samples' near-failures to the tolerance items, and re-sized four times:
# each of the three items the attribution ranks first halved, and the pulley envelope
# (upper pulley-scale bound) 25 % larger. tolerance_prices.csv: the sum T0 each saves.
#   ccl-opt run studies/tolerance_prices_n4.yaml    ->  results/tolerance_prices_n4/
name: tolerance_prices_n4
kind: size
description: >-
  The robust design of the paper's n = 4 array at 0.27 %, its attribution by tolerance
  item, and the total pretension saved by halving each of the three first items or by a
  25 % larger pulley envelope.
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
tolerance_prices: true
workers: 2
history_rows: 400
