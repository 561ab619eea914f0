name: robust_sizing
kind: paper_sizing
description: 'Nominal NLP, robust NLP and the paper''s rule for the paper''s array,
  n = 3..6, 2.5 deg, under 1-sigma tolerances (mass 3 %, inertia 5 %, spring 10 %,
  cable stiffness 10 %, pretension 10 %): sum of pretensions and the probability of
  any failure on one shared independent Monte Carlo per n.'
out: /tmp/rs_out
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
tolerance_prices: false
worst_case: false
workers: null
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
n_values:
- 3
- 4
- 5
- 6
compare_paper_pulleys: false
history_rows: 800
execution:
  scheduler: null
  workers: 2
  chunk_size: null
