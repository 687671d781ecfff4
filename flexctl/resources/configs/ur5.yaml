# The paper's study on a published 6-DOF arm: Universal Robots UR5 from its URDF plus elastic-joint
# data (robots/ur5.yaml, docs/model.md). Same rules as paper.yaml: four joint waypoints with
# v_max = 1 rad/s, PD gains from the bandwidth rule (w = 30 rad/s, zeta = 1), MPC np = 30, nc = 5.
robot: ur5

plan:
  # From the usual UR "home" pose with the elbow up (0, -90, 90, -90, -90, 0 deg); limits are
  # +-360 deg (elbow +-180). Small moves of the heavy joints, larger ones of the wrist.
  waypoints_deg:
    - [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]
    - [3.0, -87.0, 87.0, -80.0, -70.0, 20.0]
    - [6.0, -84.0, 84.0, -100.0, -110.0, -40.0]
    - [8.0, -80.0, 80.0, -120.0, -140.0, -90.0]
  v_max_rad_s: 1.0
  time_bounds_s: [0.05, 60.0]
  method: exact             # the time optimum of the 3-5-3 (docs/planning.md); ga/pso as in paper.yaml
  mode: sync
  seed: 1

control:
  pd: {w_rad_s: 30.0, zeta: 1.0}
  mpc: {np: 30, nc: 5, setpoint_bounds_deg: [-180.0, 180.0]}

sim:
  dt_s: 0.02
  pd_substeps: 30
  k_max: 705                # 14.1 s as the paper run: the motion (about 7.8 s) and a hold in which settling counts
  target: {kind: plan}

cases:
  noise: {amplitude_rad: 0.001, seeds: 10, seed: 0}
  disturbance: {amplitude_rad: 0.005, start_s: 2.0, duration_s: 1.0, joints: [1, 2, 3, 4, 5, 6]}
  external_torque: {torque_nm: 5.0, start_s: 2.0, duration_s: 1.0, joints: [1, 2, 3, 4, 5, 6]}
  state_step: {joints: [1, 2, 3, 4, 5, 6]}
