units: SI; keys carry the unit (stowed_angle_deg repeats stowed_angle_rad for the
  reader)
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
    stowed_angle_rad: 1.5707963267948966
    stowed_angle_deg: 90.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: false
  - stiffness_Nm_per_rad: 0.07734930234266114
    residual_torque_Nm: 0.081
    stowed_angle_rad: -3.141592653589793
    stowed_angle_deg: -180.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: false
  - stiffness_Nm_per_rad: 0.07734930234266114
    residual_torque_Nm: -0.081
    stowed_angle_rad: 3.141592653589793
    stowed_angle_deg: 180.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: false
  - stiffness_Nm_per_rad: 0.07734930234266114
    residual_torque_Nm: 0.081
    stowed_angle_rad: -3.141592653589793
    stowed_angle_deg: -180.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: false
  ccls:
  - radius_a_m: 0.06
    radius_b_m: 0.03
    stiffness_N_per_m: 6984.232979164335
    pretension_N: 8.260205437729596
    damping_Ns_per_m: 0.0
    bearing_friction: 0.0
    bearing_radius_a_m: 0.0
    bearing_radius_b_m: 0.0
  - radius_a_m: 0.05
    radius_b_m: 0.05
    stiffness_N_per_m: 29604.997553857902
    pretension_N: 4.268716309564722
    damping_Ns_per_m: 0.0
    bearing_friction: 0.0
    bearing_radius_a_m: 0.0
    bearing_radius_b_m: 0.0
  - radius_a_m: 0.05
    radius_b_m: 0.05
    stiffness_N_per_m: 18537.065597437704
    pretension_N: 40.44160335684417
    damping_Ns_per_m: 0.0
    bearing_friction: 0.0
    bearing_radius_a_m: 0.0
    bearing_radius_b_m: 0.0
  rhda:
    torque_Nm: 0.0
    damping_Nms_per_rad: 0.0
  friction_width_rad_s: 0.001
cable_values:
  stiffness: 'Eq. 50 on CCL-1 (exact ideal max tau_11 = 24.4246 N*m, R_a = 0.05 m,
    R_b = 0.025 m, dtheta = 2.5 deg): k = 223908 N/m for CCL 1, 2, 3'
  pretension: 'ideal: T0_i = |tau_ii,max| / (2 R_a,i) (exact ideal maximum): CCL-1
    244.246 N, CCL-2 152.018 N, CCL-3 163.94 N'
