# Hiwonder LeArm desktop arm, docs/model.md (paper Table 7). Kinematics only: the bench
# controller works per joint with a servo model (configs/learm.yaml), so no inertial data.
name: learm
description: >
  Hiwonder LeArm, six PWM-servo joints: 1 base yaw, 2 shoulder, 3 elbow, 4 wrist pitch,
  5 claw rotation, 6 claw. Paper Table 7 read as modified (Craig) DH. Joints 2-4 have parallel
  axes (a planar chain), so a link's pitch is the sum of the joint angles below it. As printed,
  joint 5's axis is also parallel to joints 2-4 although the text calls it the claw rotation;
  the table is kept as printed.
dh_convention: modified
sources:
  dh: Paper Table 7, read as modified DH (alpha_{i-1}, a_{i-1}, d_i); docs/model.md.
  limits: PWM servos take 500-2500 us, about 0-180 deg around a 1500 us centre (docs/hardware.md) -> +-90 deg.
joints:
  - {alpha_deg: 0.0,  a_m: 0.0,   d_m: 0.149, limits_deg: [-90.0, 90.0]}
  - {alpha_deg: 90.0, a_m: 0.0,   d_m: 0.0,   limits_deg: [-90.0, 90.0]}
  - {alpha_deg: 0.0,  a_m: 0.100, d_m: 0.0,   limits_deg: [-90.0, 90.0]}
  - {alpha_deg: 0.0,  a_m: 0.090, d_m: 0.0,   limits_deg: [-90.0, 90.0]}
  - {alpha_deg: 0.0,  a_m: 0.156, d_m: 0.0,   limits_deg: [-90.0, 90.0]}
  - {alpha_deg: 0.0,  a_m: 0.0,   d_m: 0.0,   limits_deg: [-90.0, 90.0]}
