name: paper_table45
kind: paper_table45
description: 'Paper Tables 4-5: the Eq. 50 stiffness (exact ideal maximum of CCL-1;
  the cubic''s k reported beside it) in the flexible model for n = 3..6 and design
  asynchronous angles 0.5..3.0 deg, against the ideal maximum and the published values;
  convergence of the flexible maximum CCL torques to the ideal ones for k = 1e4..1e10
  N/m (half decades), undamped and with 2 % cable damping.'
out: results/paper_table45
n_values:
- 3
- 4
- 5
- 6
async_deg:
- 0.5
- 1.0
- 1.5
- 2.0
- 2.5
- 3.0
sizing_method: exact
pretension_N: null
cable_damping_ratio: 0.02
table45_damped: true
convergence_n_values:
- 3
- 4
- 5
- 6
k_values_N_per_m:
- 10000.0
- 31622.8
- 100000.0
- 316228.0
- 1000000.0
- 3162280.0
- 10000000.0
- 31622800.0
- 100000000.0
- 316228000.0
- 1000000000.0
- 3162280000.0
- 10000000000.0
rate_fit_min_k_N_per_m: 100000000.0
late_window_theta1_deg: 20.0
history:
  n: 4
  async_deg: 2.5
scheme: rk4
dt_s: null
