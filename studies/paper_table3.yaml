# The seed paper's Table 3 (maximum ideal synchronous torque per n and CCL) and its
# Figure 3 curves, computed by ccl_opt for the paper's array (Tables 1-2) and set next to
# the published values. Nothing is tuned toward the paper: the gap is reported.
#   ccl-opt run studies/paper_table3.yaml    ->  results/paper_table3/
name: paper_table3
kind: paper_table3
description: >-
  Paper Table 3 and Figure 3: the exact (Newton) and cubic (Eqs. 46-49) maxima of the
  ideal synchronous torque (Eq. 45) for n = 2..6, next to the published values.
n_values: [2, 3, 4, 5, 6]   # bodies, yoke included (the paper's n)
figure3_n: 4                # Figure 3 curves for n = 4 bodies
