# The paper's simulation study (sections 5.1-5.2): planning problem, PD and MPC layers,
# the PD/hierarchical run at the paper's own GA segment times, and the two robustness cases.
robot: paper-arm

plan:
  # Paper Table 4 (deg): start, two via points, end.
  waypoints_deg:
    - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    - [-2.7887, 0.8457, -0.8627, 21.5662, -2.0823, 21.5674]
    - [-2.4565, 4.1385, -4.2978, -80.2392, -2.3538, 80.2373]
    - [-0.1005, 6.3281, -6.6750, -140.7006, -0.3724, 145.6874]
  v_max_rad_s: 1.0          # paper 5.1
  time_bounds_s: [0.05, 60.0]   # search space of every segment time (s); not stated in the paper
  method: ga                # ga | pso | exact (--method)
  mode: paper               # paper 3.3: one GA per joint, then Step 8; sync: shared times (--mode)
  seed: 1                   # --seed overrides
  ga:
    preset: default         # this project's GA; `paper` = the paper's 100 / 50 / 0.8 / 0.5
  pso: {particles: 20, iterations: 50, inertia_start: 0.9, inertia_end: 0.4, c1: 2.0, c2: 2.0}  # paper 5.1

control:
  pd:
    w_rad_s: 30.0           # default gain rule (docs/control.md); the paper gives no gains
    zeta: 1.0
  mpc:
    np: 30                  # paper 5.2
    nc: 5
    setpoint_bounds_deg: [-180.0, 180.0]   # paper 13c

sim:
  dt_s: 0.02                # paper 5.2: T
  pd_substeps: 30           # 30 PD updates per T
  k_max: 705                # paper 5.2
  target:
    kind: times
    times_s: [7.3008, 2.5050, 4.2507]      # the paper's GA result (section 5.1)

cases:
  noise: {amplitude_rad: 0.001, seeds: 10, seed: 0}
  disturbance: {amplitude_rad: 0.005, start_s: 5.0, duration_s: 1.0, joints: [1, 2, 3, 4, 5, 6]}
  # a physical torque on the links for 1 s (robustness study, not in the paper), sized so that the plain PD's
  # static link deflection would be 0.005 rad on every joint: 0.005 rad / (1/K + 1/Kp), K of the robot, Kp of
  # control.pd (w = 30 rad/s)
  external_torque: {torque_nm: [9.6663, 14.3116, 3.8915, 0.8512, 0.7594, 0.8585], start_s: 5.0, duration_s: 1.0}
