units: SI; keys carry the unit (stowed angles in deg)
array:
  n: 4
  bodies:
  - mass_kg: 1.46
    inertia_kgm2: 0.05
    length_m: 0.66
    com_m: 0.42
  - mass_kg: 11.95
    inertia_kgm2: 1.45
    length_m: 1.26
    com_m: 0.63
  - mass_kg: 11.95
    inertia_kgm2: 1.45
    length_m: 1.26
    com_m: 0.63
  - mass_kg: 17.925
    inertia_kgm2: 4.894
    length_m: 1.8900000000000001
    com_m: 0.9450000000000001
  hinges:
  - stiffness_Nm_per_rad: 0.1546986046853223
    residual_torque_Nm: -0.081
    stowed_angle_deg: 90.0
    damping_Nms_per_rad: 0.0
  - stiffness_Nm_per_rad: 0.07734930234266114
    residual_torque_Nm: 0.081
    stowed_angle_deg: -180.0
    damping_Nms_per_rad: 0.0
  - stiffness_Nm_per_rad: 0.07734930234266114
    residual_torque_Nm: -0.081
    stowed_angle_deg: 180.0
    damping_Nms_per_rad: 0.0
  - stiffness_Nm_per_rad: 0.07734930234266114
    residual_torque_Nm: 0.081
    stowed_angle_deg: -180.0
    damping_Nms_per_rad: 0.0
  ccls:
  - radius_a_m: 0.060000000599960794
    radius_b_m: 0.030000000299980397
    stiffness_N_per_m: 12018.975017260247
    pretension_N: 10.99941996021648
    damping_Ns_per_m: 0.0
  - radius_a_m: 0.05000000049991378
    radius_b_m: 0.05000000049991378
    stiffness_N_per_m: 27242.828596089148
    pretension_N: 4.0373493923263135
    damping_Ns_per_m: 0.0
  - radius_a_m: 0.050000000499991884
    radius_b_m: 0.050000000499991884
    stiffness_N_per_m: 21099.63853054672
    pretension_N: 44.90119110948766
    damping_Ns_per_m: 0.0
  rhda:
    torque_Nm: 0.0
    damping_Nms_per_rad: 0.0
cable_values:
  stiffness: 'Eq. 50 on CCL-1 (exact ideal max tau_11 = 24.4246 N*m, R_a = 0.05 m,
    R_b = 0.025 m, dtheta = 2.5 deg): k = 223908 N/m for CCL 1, 2, 3'
  pretension: 'ideal: T0_i = |tau_ii,max| / (2 R_a,i) (exact ideal maximum): CCL-1
    244.246 N, CCL-2 152.018 N, CCL-3 163.94 N'
