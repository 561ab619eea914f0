# Sizing that survives the hardware: for the paper's array, n = 3..6, at a
# 2.5 deg limit and the tolerances of montecarlo_paper_n4.yaml, three designs side by side:
#   paper:      the paper's rule (Eq. 50 on CCL-1 for one cable, T0_i = ideal max |dF_i|);
#   nlp:        the nominal NLP (every constraint active on the nominal hardware);
#   nlp_robust: the tolerance-robust NLP (scenario refinement, then the pretension stage),
#               accepted only by an independent Monte Carlo whose one-sided 95 %
#               Clopper-Pearson upper bound of P(any failure) is <= 0.27 %.
# All three are evaluated on the same independent samples (the robust design's
# verification seed), so each sum T0 comes with its failure probability: the price of
# robustness. About 22 minutes on 2 cores (the four robust designs run side by side, one process each).
#   ccl-opt run studies/robust_sizing.yaml    ->  results/robust_sizing/
name: robust_sizing
kind: paper_sizing
description: >-
  Nominal NLP, robust NLP and the paper's rule for the paper's array, n = 3..6, 2.5 deg, under
  1-sigma tolerances (mass 3 %, inertia 5 %, spring 10 %, cable stiffness 10 %, pretension
  10 %): sum of pretensions and the probability of any failure on one shared independent
  Monte Carlo per n.
n_values: [3, 4, 5, 6]
max_async: 2.5 deg
stiffness: free
pretension: free
pulley: free
stiffness_bounds: [1e3 N/m, 1e7 N/m]
pretension_bounds: [0 N, 1e5 N]
pulley_scale_bounds: [0.5, 2.0]
compare_paper_pulleys: false
tolerances:
  mass: 3 %
  inertia: 5 %
  spring: 10 %
  cable_stiffness: 10 %
  pretension: 10 %
distribution: normal
truncate_sigma: 3
pretension_loss: 0 %
max_failure_probability: 0.27 %
history_rows: 800
execution:
  workers: 2       # the designs run side by side, one process each
