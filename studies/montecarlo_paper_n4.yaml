# Monte Carlo of the paper's n = 4 array (yoke + 3 panels, Tables 1-2) with the paper's
# design: one cable stiffness from Eq. 50 on CCL-1 at 2.5 deg, each CCL's pretension its
# ideal max |dF_i|. The design is fixed (resolved once on the nominal array); the hardware
# varies: every body's mass and inertia, every hinge spring (rate and residual torque
# together), every CCL's stiffness and pretension get their own factor 1 + tol*z, z standard
# normal truncated at +-3. Tolerances are illustrative manufacturing spreads (1 sigma).
#   ccl-opt run studies/montecarlo_paper_n4.yaml    ->  results/montecarlo_paper_n4/
name: montecarlo_paper_n4
kind: montecarlo
description: >-
  1000 samples of the paper's n = 4 array with the paper's CCL design under mass, inertia,
  spring, cable-stiffness and pretension tolerances: distributions of the max tension, max
  asynchronous angle and deployment time; probabilities of slack and of a broken 2.5 deg limit.
array:
  paper: {n: 4}
  cable: {stiffness: {eq50: 2.5 deg}, pretension: ideal}
samples: 1000
seed: 20240601
distribution: normal
truncate_sigma: 3
tolerances:
  mass: 3 %
  inertia: 5 %
  spring: 10 %
  cable_stiffness: 10 %
  pretension: 10 %
max_async: 2.5 deg
max_failure_probability: null   # reported, not a criterion
history_rows: 2000
