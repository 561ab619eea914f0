name: unequal_panels
kind: simulate
description: Yoke + 3 panels, outer panel 1.5x longer (Haynie-Kriger-like), cable
  sized by the paper's rule (Eq. 50 on CCL-1 at 2.5 deg, T0 = ideal max |dF|), deployed
  by the flexible model.
out: results/unequal_panels
max_async: 2.5 deg
allowable_load: null
dt: null
scheme: null
rtol: 0.0001
t_max: 600.0 s
cable_law: tension_only
stop: latch1
array:
  pulley_scale: 1.0
  rhda: null
  friction: null
  latch: null
  n: 4
  yoke:
    mass: 1.46 kg
    inertia: 0.05 kg*m^2
    length: 0.66 m
    com: 0.42 m
  panel:
    mass: 11.95 kg
    inertia: 1.45 kg*m^2
    length: 1.26 m
    com: 0.63 m
  overrides:
  - body: 4
    mass: 17.925 kg
    inertia: 4.894 kg*m^2
    length: 1.8900000000000001 m
    com: 0.9450000000000001 m
  root_hinge:
    spring: 0.1546986046853223 N*m/rad
    residual_torque: 0.081 N*m
    stowed: 90.0 deg
    damping: 0.0 N*m*s/rad
  panel_hinge:
    spring: 0.07734930234266114 N*m/rad
    residual_torque: 0.081 N*m
    stowed: 180.0 deg
    damping: 0.0 N*m*s/rad
  root_pulley:
    diameter: 0.1 m
    radius: null
  panel_pulley:
    diameter: 0.05 m
    radius: null
  cable:
    stiffness:
      eq50: 2.5 deg
      method: exact
    pretension: ideal
    damping: 0.0 N*s/m
criteria:
- latch
- async
- slack
history_rows: 2000
