name: robust_locked_wing
kind: size
description: The robust CCL design of a 5-body wing with perfect locks at every hinge,
  bearing friction and pulleys of at most 60 mm radius, 2.5 deg limit, 1-sigma tolerances,
  P(any failure) <= 0.27 % accepted by an independent Monte Carlo.
out: /tmp/rlw_out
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
  friction:
    bearing_friction: 0.004
    bearing_radius: 0.005 m
    hinge_torque: 0.0 N*m
    width: 0.001 rad/s
  latch:
    stiffness: 0.0 N*m/rad
    damping: 0.0 N*m*s/rad
    lock: true
  n: 5
  yoke:
    mass: 2.1 kg
    inertia: 0.08 kg*m^2
    length: 0.7000000000000001 m
    com: 0.38 m
  panel:
    mass: 9.8 kg
    inertia: 1.21 kg*m^2
    length: 1.1 m
    com: 0.55 m
  overrides:
  - body: 5
    mass: 11.76 kg
    inertia: 2.028 kg*m^2
    length: 1.3 m
    com: 0.65 m
  root_hinge:
    spring: 0.17188733853924698 N*m/rad
    residual_torque: 0.09 N*m
    stowed: null
    damping: 0.0 N*m*s/rad
  panel_hinge:
    spring: 0.08594366926962349 N*m/rad
    residual_torque: 0.09 N*m
    stowed: null
    damping: 0.0 N*m*s/rad
  root_pulley:
    diameter: 0.09 m
    radius: null
  panel_pulley:
    diameter: 0.045 m
    radius: null
  cable:
    stiffness:
      eq50: 2.5 deg
      method: exact
    pretension: ideal
    damping: 0.0 N*s/m
history_rows: 800
