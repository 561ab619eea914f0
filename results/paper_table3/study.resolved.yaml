name: paper_table3
kind: paper_table3
description: 'Paper Table 3 and Figure 3: the exact (Newton) and cubic (Eqs. 46-49)
  maxima of the ideal synchronous torque (Eq. 45) for n = 2..6, next to the published
  values.'
out: results/paper_table3
n_values:
- 2
- 3
- 4
- 5
- 6
figure3_n: 4
