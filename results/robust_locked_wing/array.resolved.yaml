units: SI; keys carry the unit (stowed_angle_deg repeats stowed_angle_rad for the
  reader)
array:
  n: 5
  bodies:
  - mass_kg: 2.1
    inertia_kgm2: 0.08
    length_m: 0.7000000000000001
    com_m: 0.38
  - mass_kg: 9.8
    inertia_kgm2: 1.21
    length_m: 1.1
    com_m: 0.55
  - mass_kg: 9.8
    inertia_kgm2: 1.21
    length_m: 1.1
    com_m: 0.55
  - mass_kg: 9.8
    inertia_kgm2: 1.21
    length_m: 1.1
    com_m: 0.55
  - mass_kg: 11.76
    inertia_kgm2: 2.028
    length_m: 1.3
    com_m: 0.65
  hinges:
  - stiffness_Nm_per_rad: 0.17188733853924698
    residual_torque_Nm: -0.09
    stowed_angle_rad: 1.5707963267948966
    stowed_angle_deg: 90.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: true
  - stiffness_Nm_per_rad: 0.08594366926962349
    residual_torque_Nm: 0.09
    stowed_angle_rad: -3.141592653589793
    stowed_angle_deg: -180.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: true
  - stiffness_Nm_per_rad: 0.08594366926962349
    residual_torque_Nm: -0.09
    stowed_angle_rad: 3.141592653589793
    stowed_angle_deg: 180.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: true
  - stiffness_Nm_per_rad: 0.08594366926962349
    residual_torque_Nm: 0.09
    stowed_angle_rad: -3.141592653589793
    stowed_angle_deg: -180.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: true
  - stiffness_Nm_per_rad: 0.08594366926962349
    residual_torque_Nm: -0.09
    stowed_angle_rad: 3.141592653589793
    stowed_angle_deg: 180.0
    damping_Nms_per_rad: 0.0
    friction_torque_Nm: 0.0
    latch_stiffness_Nm_per_rad: 0.0
    latch_damping_Nms_per_rad: 0.0
    latch_lock: true
  ccls:
  - radius_a_m: 0.06
    radius_b_m: 0.03
    stiffness_N_per_m: 27238.710802514157
    pretension_N: 40.1983100474248
    damping_Ns_per_m: 0.0
    bearing_friction: 0.004
    bearing_radius_a_m: 0.005
    bearing_radius_b_m: 0.005
  - radius_a_m: 0.045
    radius_b_m: 0.045
    stiffness_N_per_m: 10994.206668028608
    pretension_N: 16.90349721052049
    damping_Ns_per_m: 0.0
    bearing_friction: 0.004
    bearing_radius_a_m: 0.005
    bearing_radius_b_m: 0.005
  - radius_a_m: 0.045
    radius_b_m: 0.045
    stiffness_N_per_m: 42114.08953878594
    pretension_N: 50.033725204340975
    damping_Ns_per_m: 0.0
    bearing_friction: 0.004
    bearing_radius_a_m: 0.005
    bearing_radius_b_m: 0.005
  - radius_a_m: 0.045
    radius_b_m: 0.045
    stiffness_N_per_m: 22851.4556846931
    pretension_N: 48.52962142100669
    damping_Ns_per_m: 0.0
    bearing_friction: 0.004
    bearing_radius_a_m: 0.005
    bearing_radius_b_m: 0.005
  rhda:
    torque_Nm: 0.0
    damping_Nms_per_rad: 0.0
  friction_width_rad_s: 0.001
cable_values:
  stiffness: 'Eq. 50 on CCL-1 (exact ideal max tau_11 = -54.8865 N*m, R_a = 0.045
    m, R_b = 0.0225 m, dtheta = 2.5 deg): k = 621189 N/m for CCL 1, 2, 3, 4'
  pretension: 'ideal: T0_i = |tau_ii,max| / (2 R_a,i) (exact ideal maximum): CCL-1
    609.85 N, CCL-2 409.774 N, CCL-3 205.774 N, CCL-4 162.434 N'
