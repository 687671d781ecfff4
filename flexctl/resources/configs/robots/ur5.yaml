# Universal Robots UR5, 6 joints, from its published URDF plus elastic-joint data (docs/model.md).
name: ur5
description: >
  Universal Robots UR5 (6-DOF) read from ur5.urdf (ros-industrial ur_description via
  example-robot-data), chain base_link -> tool0 (the tool flange). The elastic-joint data are not
  in the URDF: plausible harmonic-drive values, see sources and docs/model.md.
urdf: ur5.urdf
base_link: base_link
tip_link: tool0
gravity_m_s2: [0.0, 0.0, -9.81]
elastic:
  # joints 1-3 (150 N m rated) and 4-6 (28 N m rated)
  stiffness_nm_rad: [3.0e4, 3.0e4, 3.0e4, 8.0e3, 8.0e3, 8.0e3]
  motor_inertia_kg_m2: [6.0e-5, 6.0e-5, 6.0e-5, 1.5e-5, 1.5e-5, 1.5e-5]
  gear_ratio: 101.0
  spring_damping_nms_rad: 0.0
sources:
  stiffness: >
    Not published by Universal Robots. Chosen in the range of the Harmonic Drive CSF/CSG
    catalogue's torsional stiffness (K3) for the gear sizes that carry 150 N m (joints 1-3) and
    28 N m (joints 4-6) rated torque; plausible, not measured, values.
  motor: >
    Rotor inertia not published; Jm = 6e-5 kg m^2 (joints 1-3) and 1.5e-5 (joints 4-6) are typical
    of frameless motors of the joints' size. G = 101 is the harmonic-drive ratio commonly reported
    for UR joints (not confirmed by a manufacturer document). Reflected J = Jm G^2 = 0.612 and
    0.153 kg m^2.
  damping: none (as the paper's model); spring damping and friction may be configured.
