# The paper's sizing method against the NLP, for the paper's array,
# n = 3..6, at a 2.5 deg limit:
#   paper: Eq. 50 on CCL-1 (exact ideal maximum), one k for every CCL; T0_i = the CCL's
#          largest ideal tension change |tau_ii,max|/(2 R_a,i); the paper's pulleys;
#   NLP:   ccl_opt.size_ccl, min sum T0 over the flexible deployment, k, T0 and pulley scale
#          free per CCL within the bounds below, verified by re-simulation at half its step.
# Both designs are re-simulated (ccl_opt.sizing.verify) and their margins reported.
#   ccl-opt run studies/paper_sizing.yaml    ->  results/paper_sizing/
name: paper_sizing
kind: paper_sizing
description: >-
  The paper's sizing (Eq. 50 + pretension = largest ideal tension change) and the NLP's, for
  the paper's array, n = 3..6, 2.5 deg: pretension, stiffness, pulley radii, binding
  constraints, verified margins, IPOPT status, iterations and wall time.
n_values: [3, 4, 5, 6]
max_async: 2.5 deg
stiffness: free
pretension: free
pulley: free
stiffness_bounds: [1e3 N/m, 1e7 N/m]
pretension_bounds: [0 N, 1e5 N]
pulley_scale_bounds: [0.5, 2.0]
history_rows: 800   # rows of each verification history CSV (every k-th node and the latch)
execution:
  workers: 1       # one design at a time, so that each NLP's wall time is its own
