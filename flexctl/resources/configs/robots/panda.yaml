# Franka Emika Panda, 7 joints, from its published URDF plus elastic-joint data (docs/model.md).
name: panda
description: >
  Franka Emika Panda (7-DOF) read from panda.urdf (franka_description via example-robot-data),
  chain panda_link0 -> panda_link8 (the flange): the hand (fixed) and the fingers (prismatic,
  off the chain, locked at 0) are merged into link 7. The elastic-joint data are not in the URDF:
  plausible harmonic-drive values, see sources and docs/model.md.
urdf: panda.urdf
base_link: panda_link0
tip_link: panda_link8
gravity_m_s2: [0.0, 0.0, -9.81]
elastic:
  # joints 1-4 (87 N m rated) and 5-7 (12 N m rated) have different drive sizes
  stiffness_nm_rad: [1.5e4, 1.5e4, 1.5e4, 1.5e4, 5.0e3, 5.0e3, 5.0e3]
  motor_inertia_kg_m2: [4.0e-5, 4.0e-5, 4.0e-5, 4.0e-5, 1.0e-5, 1.0e-5, 1.0e-5]
  gear_ratio: 100.0
  spring_damping_nms_rad: 0.0
sources:
  stiffness: >
    Not published by Franka. Chosen in the range of the Harmonic Drive CSF/CSG catalogue's
    torsional stiffness (K3, high-torque region) for gear sizes that carry the joints' rated
    torques (about 1e4 N m/rad and above for joints 1-4, a few 1e3 for the small wrist drives);
    the catalogue's low-torque stiffness K1 is about a third of K3, so these are plausible, not
    measured, values.
  motor: >
    Rotor inertia Jm and gear ratio G not published by Franka. Jm = 4e-5 kg m^2 (joints 1-4) and
    1e-5 (joints 5-7) are typical of frameless torque motors of the joints' size; G = 100 is a
    common harmonic-drive ratio. Reflected J = Jm G^2 = 0.4 and 0.1 kg m^2.
  damping: none (as the paper's model); spring damping and friction may be configured.
