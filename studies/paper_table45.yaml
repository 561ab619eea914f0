# The seed paper's Tables 4-5: one cable stiffness for all CCLs from Eq. 50, sized on CCL-1,
#   k = |tau_11,max| / (2 R1 R2 dtheta)      (R1 = 50 mm, R2 = 25 mm, dtheta in rad),
# put into the flexible model (Eq. 21 with Eqs. 28-29), deployed from rest to latch, and its
# max |tau_11| and max |async| set next to the ideal maximum and the published values; plus a
# convergence table of the flexible max |tau_ii| against the ideal one as k grows, with and
# without a little cable damping. Nothing is tuned toward the paper: the gap is reported.
#   ccl-opt run studies/paper_table45.yaml    ->  results/paper_table45/
#
# Cable damping of the damped runs (cable_damping_ratio = zeta), per CCL i:
#   c_i = zeta * sqrt(2 k m_eff,i)   [N*s/m]
#   m_eff,i = 1 / (g_i^T M(theta = 0)^-1 g_i)   [kg],   g_i = (R_a at hinge i, R_b at hinge i+1) [m]
# The CCL's stretch s_i = R_a theta_i + R_b theta_(i+1) has stiffness 2k and damping 2 c_i (two
# strands), so zeta is the damping ratio of that coordinate at the deployed configuration, where
# the torque peak lies. zeta = 0.02: a few per cent is the usual order for cables and
# mechanisms, and it is held fixed as k varies (c grows as k^1/2). The modal damping ratios it
# gives are written to damping.csv.
name: paper_table45
kind: paper_table45
description: >-
  Paper Tables 4-5: the Eq. 50 stiffness (exact ideal maximum of CCL-1; the cubic's k reported
  beside it) in the flexible model for n = 3..6 and design asynchronous angles 0.5..3.0 deg,
  against the ideal maximum and the published values; convergence of the flexible maximum CCL
  torques to the ideal ones for k = 1e4..1e10 N/m (half decades), undamped and with 2 % cable
  damping.
n_values: [3, 4, 5, 6]
async_deg: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
sizing_method: exact
pretension_N: null          # null: each CCL's T0 = its ideal max |dF_i| (only sets the slack flags)
cable_damping_ratio: 0.02
table45_damped: true
convergence_n_values: [3, 4, 5, 6]
# 1e4..1e10 N/m: the damped error only starts to fall as a power of k above ~1e8 (the
# default step shrinks as k^-1/2; 1e10 N/m is ~6 s for n = 6).
k_values_N_per_m: [1.0e4, 3.16228e4, 1.0e5, 3.16228e5, 1.0e6, 3.16228e6, 1.0e7, 3.16228e7,
                   1.0e8, 3.16228e8, 1.0e9, 3.16228e9, 1.0e10]
rate_fit_min_k_N_per_m: 1.0e8
late_window_theta1_deg: 20.0
history: {n: 4, async_deg: 2.5}
scheme: rk4
dt_s: null                  # null: 1/60 of the fastest linearized mode's period, capped at 2 ms
