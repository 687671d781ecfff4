# The generalisation suite on a second arm: the Franka Emika Panda (7 joints) from its published URDF plus
# elastic-joint data (robots/panda.yaml, docs/model.md). Same rules as suite.yaml; its tuned overlays
# (flexctl/resources/tuned/suite-panda/) come from smaller searches than the paper arm's (20 trials on 20
# train scenarios each, against 50 on 50).
robot: panda

plan:
  # the suite draws its own waypoints and speed limit; these validate the planning section
  waypoints_deg:
    - [0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0]
    - [3.0, -42.0, 2.0, -130.0, 20.0, 95.0, 20.0]
    - [6.0, -38.0, 4.0, -125.0, -40.0, 100.0, -40.0]
    - [8.0, -35.0, 5.0, -120.0, -90.0, 105.0, -90.0]
  v_max_rad_s: 1.0
  time_bounds_s: [0.05, 60.0]
  method: exact

control:
  pd: {w_rad_s: 30.0, zeta: 1.0}
  mpc: {np: 30, nc: 5, setpoint_bounds_deg: [-180.0, 180.0]}

sim:
  dt_s: 0.02
  pd_substeps: 30
  target: {kind: times, times_s: [2.0, 2.0, 2.0]}   # each scenario sets its own

cases:
  # the torque pulse's size on every joint (scaled by suite.disturbance.torque_scale)
  external_torque: {torque_nm: 5.0, start_s: 2.0, duration_s: 1.0, joints: [1, 2, 3, 4, 5, 6, 7]}
  state_step: {joints: [1, 2, 3, 4, 5, 6, 7]}
  disturbance: {joints: [1, 2, 3, 4, 5, 6, 7]}

compare:
  strategies: [pd, pd-gravity, feedforward, feedforward-i, torque-feedback, hierarchical, hierarchical-ff]
  baseline: feedforward

suite:
  seed: 2026
  train: 50
  test: 200
  trajectory: {limit_fraction: 0.2, min_travel_deg: 5.0, v_max_rad_s: {uniform: [0.75, 2.0]}, hold_s: 2.0}
  plant:
    stiffness_scale: {uniform: [0.5, 2.0]}
    link_mass_scale: {uniform: [0.8, 1.2]}
    motor_inertia_scale: {uniform: [0.7, 1.5]}
    viscous_friction_nm_s_rad: {uniform: [0.0, 1.0]}
    spring_damping_nm_s_rad: {uniform: [0.0, 10.0]}
  sensing:
    noise_probability: 0.3
    noise_amplitude_rad: {uniform: [2.0e-4, 1.0e-3]}
    encoder_probability: 0.3
    encoder_counts: [1024, 4096, 16384, 65536]
    delay_probability: 0.3
    delay_s: {uniform: [0.0, 0.02]}
  disturbance: {probability: 0.3333, kinds: [external_torque, state_step, payload]}
