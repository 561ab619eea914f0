script: python -m ccl_opt.paper.table3_gap
n_values:
- 2
- 3
- 4
- 5
- 6
readings:
  a0: faithful (ccl_opt.paper_array, exact maximum)
  a1: 'springs: no residual torque (neutral at theta = 0)'
  a2: 'springs: Table 2 sign labels literal (-0.081 root/odd, +0.081 even, at theta
    = 0)'
  a3: 'springs: preload 0.081 N*m is the torque at the stowed angle'
  b1: yoke mass centre from the other end, e1 = l1 - e1 = 0.24 m
  c1: Table 1 inertia about the hinge, J_c = J - m e^2
  c2: parallel-axis term counted twice, J_c = J + m e^2
  d1: maximum on a 1-deg grid (faithful curve)
  d2: maximum on a 0.1-deg grid (faithful curve)
  d3: cubic of ccl_opt (5 samples 2 deg apart at the 1-deg peak)
  d4: cubic through 4 samples on [0, 10] deg
  d5: cubic through 4 samples on [0, 20] deg
  d6: cubic through 4 samples on [0, 30] deg
  d7: 'diagnostic: faithful curve at Table 3''s angle'
  e0: Eq. 34 as cos((d_j - d_k) theta1), independent evaluation (check = a0)
  e1: Eq. 34 literal, cos(d_j - d_k)*theta1, J' = dJ/dtheta1
  e2: Eq. 34 and Eq. 36 literal (J' = -2 sum ... (d_j-d_k) sin(d_j-d_k)*theta1)
  f1: yoke mass centre at mid-length, e1 = l1/2 = 0.33 m
  f2: spring stiffness N*mm/deg used as per radian (k/57.3)
  f3: n counts panels without the yoke
  f4: cable stiffness, pretension or pulley radii
