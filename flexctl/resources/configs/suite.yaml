# The generalisation suite of the paper arm (docs/suite.md): every strategy on generated scenarios it
# was never tuned on. `flexctl tune suite.yaml --strategy NAME` searches a strategy's settings on the
# train split; `flexctl suite suite.yaml --tuned DIR ...` judges on the test split.
robot: paper-arm

plan:
  # the suite draws its own waypoints and speed limit; these are the planning problem's other settings
  waypoints_deg:
    - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    - [-2.7887, 0.8457, -0.8627, 21.5662, -2.0823, 21.5674]
    - [-2.4565, 4.1385, -4.2978, -80.2392, -2.3538, 80.2373]
    - [-0.1005, 6.3281, -6.6750, -140.7006, -0.3724, 145.6874]
  v_max_rad_s: 1.0
  time_bounds_s: [0.05, 60.0]
  method: exact

control:
  pd: {w_rad_s: 30.0, zeta: 1.0}
  mpc: {np: 30, nc: 5, setpoint_bounds_deg: [-180.0, 180.0]}

sim:
  dt_s: 0.02
  pd_substeps: 30
  target: {kind: times, times_s: [7.3008, 2.5050, 4.2507]}   # the paper's; each scenario sets its own

cases:
  # the torque pulse's per-joint size (scaled by suite.disturbance.torque_scale): the plain PD's static
  # link deflection 0.005 rad on every joint, as in paper.yaml
  external_torque: {torque_nm: [9.6663, 14.3116, 3.8915, 0.8512, 0.7594, 0.8585], start_s: 5.0, duration_s: 1.0}

compare:
  strategies: [pd, pd-gravity, feedforward, feedforward-i, torque-feedback, hierarchical, hierarchical-ff]
  baseline: feedforward

suite:
  seed: 2026
  train: 50
  test: 200
  include: [paper]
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
