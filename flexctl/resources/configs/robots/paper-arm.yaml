# The paper's 6-DOF flexible-joint arm (PUMA-560-like), docs/model.md.
name: paper-arm
description: >
  PUMA-560-like arm of the paper (Table 2), standard DH, terminal point = origin of frame 6
  (the wrist centre: it depends on joints 1-3 only). Classic PUMA 560 inertial data
  (Armstrong / Corke, as in the Robotics Toolbox); motor inertias reflected to the link
  side (J = Jm G^2) live in the motor equation only, never in H(q).
dh_convention: standard
gravity_m_s2: [0.0, 0.0, -9.81]      # 9.81 m/s^2 along -z of the base frame (docs/model.md)
sources:
  dh: >
    Paper Table 2 (alpha, a, d). Table 2 prints a2 = 431 mm; its Table 3 points are only
    reproduced with the classic PUMA a2 = 431.8 mm together with d4 = 431 mm (docs/model.md), so
    those are used. Joint 2 carries a +90 deg offset (theta2 = q2 + 90 deg), with which FK of
    the Table 4 waypoints matches Table 3 within 0.5 mm.
  inertia: Classic PUMA 560 link masses, COM and inertias about the COM (Armstrong 1986 / Corke, Robotics Toolbox mdl_puma560).
  motor: Jm = 200e-6 kg m^2 (joints 1-3), 33e-6 (joints 4-6); gear ratios from mdl_puma560; J = Jm G^2.
  stiffness: K = 1e4 N m/rad on every joint (paper section 5.2).
  damping: none (the paper's model); spring damping and friction may be configured.
joints:
  - {alpha_deg: 90.0,  a_m: 0.0,    d_m: 0.0,   offset_deg: 0.0,
     mass_kg: 0.0,  com_m: [0.0, 0.0, 0.0],          inertia_kg_m2: [0.0, 0.35, 0.0],
     motor_inertia_kg_m2: 200.0e-6, gear_ratio: -62.6111, stiffness_nm_rad: 1.0e4}
  - {alpha_deg: 0.0,   a_m: 0.4318, d_m: 0.0,   offset_deg: 90.0,
     mass_kg: 17.4, com_m: [-0.3638, 0.006, 0.2275], inertia_kg_m2: [0.13, 0.524, 0.539],
     motor_inertia_kg_m2: 200.0e-6, gear_ratio: 107.815,  stiffness_nm_rad: 1.0e4}
  - {alpha_deg: -90.0, a_m: 0.0203, d_m: 0.150, offset_deg: 0.0,
     mass_kg: 4.8,  com_m: [-0.0203, -0.0141, 0.070], inertia_kg_m2: [0.066, 0.086, 0.0125],
     motor_inertia_kg_m2: 200.0e-6, gear_ratio: -53.7063, stiffness_nm_rad: 1.0e4}
  - {alpha_deg: 90.0,  a_m: 0.0,    d_m: 0.431, offset_deg: 0.0,
     mass_kg: 0.82, com_m: [0.0, 0.019, 0.0],         inertia_kg_m2: [1.8e-3, 1.3e-3, 1.8e-3],
     motor_inertia_kg_m2: 33.0e-6,  gear_ratio: 76.0364,  stiffness_nm_rad: 1.0e4}
  - {alpha_deg: -90.0, a_m: 0.0,    d_m: 0.0,   offset_deg: 0.0,
     mass_kg: 0.34, com_m: [0.0, 0.0, 0.0],           inertia_kg_m2: [0.3e-3, 0.4e-3, 0.3e-3],
     motor_inertia_kg_m2: 33.0e-6,  gear_ratio: 71.923,   stiffness_nm_rad: 1.0e4}
  - {alpha_deg: 0.0,   a_m: 0.0,    d_m: 0.0,   offset_deg: 0.0,
     mass_kg: 0.09, com_m: [0.0, 0.0, 0.032],         inertia_kg_m2: [0.15e-3, 0.15e-3, 0.04e-3],
     motor_inertia_kg_m2: 33.0e-6,  gear_ratio: 76.686,   stiffness_nm_rad: 1.0e4}
