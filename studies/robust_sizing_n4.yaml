# The flagship: robust sizing of the paper's n = 4 array at a 2.5 deg limit, under the
# tolerances of montecarlo_paper_n4.yaml (1 sigma: mass 3 %, inertia 5 %, springs 10 %,
# cable stiffness 10 %, pretension 10 %; normal, truncated at 3 sigma). Three designs on one
# independent Monte Carlo (the robust design's verification samples, a seed never used
# while sizing): the paper's rule, the nominal NLP (the global search's optimum), and the
# robust NLP (scenario refinement from the robust global search's best basin, then the
# pretension stage), accepted only if the one-sided 95 % Clopper-Pearson upper bound of
# P(any failure) is at most 0.27 %. report.html shows the verdict, the designs and the plots.
#   ccl-opt run studies/robust_sizing_n4.yaml    ->  results/robust_sizing_n4/
name: robust_sizing_n4
kind: paper_sizing
description: >-
  The paper's rule, the nominal NLP and the robust NLP for the paper's n = 4 array, 2.5 deg,
  under 1-sigma tolerances (mass 3 %, inertia 5 %, spring 10 %, cable stiffness 10 %,
  pretension 10 %): sum of pretensions and the probability of any failure on one shared
  independent Monte Carlo.
n_values: [4]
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
  workers: 2
