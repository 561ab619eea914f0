name: tolerance_prices_n4
kind: size
description: The robust design of the paper's n = 4 array at 0.27 %, its attribution
  by tolerance item, and the total pretension saved by halving each of the three first
  items or by a 25 % larger pulley envelope.
out: /tmp/tp_out
distribution: normal
truncate_sigma: 3.0
tolerances:
  mass: 0.03
  inertia: 0.05
  spring: 0.1
  cable_stiffness: 0.1
  pretension: 0.1
pretension_loss: 0.0
max_failure_probability: 0.0027
verification_samples: null
verification_seed: 881203517
scenario_seed: 1
pretension_seed: 2
pretension_samples: 4000
scenario_samples: null
scenarios_per_round: null
max_rounds: 12
search_margin: 0.05
robust_starts: 4
tolerance_prices: true
worst_case: false
workers: 2
max_async: 2.5 deg
allowable_load: null
stiffness: free
pretension: free
pulley: free
stiffness_bounds:
- 1000.0 N/m
- 10000000.0 N/m
pretension_bounds:
- 0.0 N
- 100000.0 N
pulley_scale_bounds:
- 0.5
- 2.0
max_radius: null
derive_k_from_EA: false
stiffness_weight: 0.001
discretization_margin: 0.005
n_steps: null
warm_start: paper
max_refinements: 3
verify: true
verify_rounds: 3
ipopt: {}
search: global
search_points: null
search_solves: null
search_seed: 0
min_pretension: 0.0 N
radius_step: null
stiffness_step: null
stiffness_catalogue: null
motorization: null
array:
  pulley_scale: 1.0
  rhda: null
  friction: null
  latch: null
  paper:
    n: 4
  overrides: []
  cable:
    stiffness: 100000.0 N/m
    pretension: 100.0 N
    damping: 0.0 N*s/m
history_rows: 400
