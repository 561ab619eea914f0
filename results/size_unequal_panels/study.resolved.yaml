name: size_unequal_panels
kind: size
description: The NLP's CCL design for the unequal-panel array (outer panel 1.5x longer),
  2.5 deg limit, pulley radius <= 60 mm, verified by re-simulation.
out: results/size_unequal_panels
distribution: normal
truncate_sigma: 3.0
tolerances: null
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
max_radius: 0.06 m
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
  n: 4
  yoke:
    mass: 1.46 kg
    inertia: 0.05 kg*m^2
    length: 0.66 m
    com: 0.42 m
  panel:
    mass: 11.95 kg
    inertia: 1.45 kg*m^2
    length: 1.26 m
    com: 0.63 m
  overrides:
  - body: 4
    mass: 17.925 kg
    inertia: 4.894 kg*m^2
    length: 1.8900000000000001 m
    com: 0.9450000000000001 m
  root_hinge:
    spring: 0.1546986046853223 N*m/rad
    residual_torque: 0.081 N*m
    stowed: null
    damping: 0.0 N*m*s/rad
  panel_hinge:
    spring: 0.07734930234266114 N*m/rad
    residual_torque: 0.081 N*m
    stowed: null
    damping: 0.0 N*m*s/rad
  root_pulley:
    diameter: 0.1 m
    radius: null
  panel_pulley:
    diameter: 0.05 m
    radius: null
  cable:
    stiffness:
      eq50: 2.5 deg
      method: exact
    pretension: ideal
    damping: 0.0 N*s/m
history_rows: 2000
