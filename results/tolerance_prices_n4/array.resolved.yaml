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
  - mass_kg: 11.95
    inertia_kgm2: 1.45
    length_m: 1.26
    com_m: 0.63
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
  - radius_a_m: 0.1
    radius_b_m: 0.05
    stiffness_N_per_m: 17676.39925771812
    pretension_N: 8.31728161560743
    damping_Ns_per_m: 0.0
    bearing_friction: 0.0
    bearing_radius_a_m: 0.0
    bearing_radius_b_m: 0.0
  - radius_a_m: 0.05
    radius_b_m: 0.05
    stiffness_N_per_m: 2315.041619349108
    pretension_N: 5.641772402871914
    damping_Ns_per_m: 0.0
    bearing_friction: 0.0
    bearing_radius_a_m: 0.0
    bearing_radius_b_m: 0.0
  - radius_a_m: 0.05
    radius_b_m: 0.05
    stiffness_N_per_m: 11911.099157987392
    pretension_N: 28.619160355493076
    damping_Ns_per_m: 0.0
    bearing_friction: 0.0
    bearing_radius_a_m: 0.0
    bearing_radius_b_m: 0.0
  rhda:
    torque_Nm: 0.0
    damping_Nms_per_rad: 0.0
  friction_width_rad_s: 0.001
cable_values: as given
