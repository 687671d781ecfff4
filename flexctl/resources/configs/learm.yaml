# Hiwonder LeArm bench (docs/hardware.md, paper 5.3): ESP32 board, three BWT901CL sensors on links 2-4.
# `flexctl hw configs/learm.yaml --port /dev/ttyUSB0 --sensor-port upper_arm=/dev/rfcomm0 ...`
# Bring a new arm up first (docs/hardware.md): hw probe, hw calibrate, hw identify, then run with
# --calibration cal/calibration.yaml --servo-model id/servo_model.yaml (or calibration_file /
# servo_model_file below).
robot: learm

hw:
  period_s: 0.02            # T (paper 5.2)
  board: esp32              # esp32 (version, go home, read-back) | lsc6 (battery)
  arm_baud: 9600
  # joint i = servo 7 - i (docs/hardware.md). pulse_us = centre_us + sign * us_per_deg * angle_deg
  servos:
    - {joint: 1, servo_id: 6, centre_us: 1500, sign: 1, us_per_deg: 11.111, min_us: 500, max_us: 2500, limits_deg: [-90, 90]}
    - {joint: 2, servo_id: 5, centre_us: 1500, sign: 1, us_per_deg: 11.111, min_us: 600, max_us: 2400, limits_deg: [-80, 80]}
    - {joint: 3, servo_id: 4, centre_us: 1500, sign: 1, us_per_deg: 11.111, min_us: 600, max_us: 2400, limits_deg: [-80, 80]}
    - {joint: 4, servo_id: 3, centre_us: 1500, sign: 1, us_per_deg: 11.111, min_us: 600, max_us: 2400, limits_deg: [-80, 80]}
    - {joint: 5, servo_id: 2, centre_us: 1500, sign: 1, us_per_deg: 11.111, min_us: 500, max_us: 2500, limits_deg: [-90, 90]}
    - {joint: 6, servo_id: 1, centre_us: 1500, sign: 1, us_per_deg: 11.111, min_us: 900, max_us: 2100, limits_deg: [-50, 50]}
  servo_model:              # what the MPC predicts with: first-order lag + rate limit (hw identify adds more)
    time_constant_s: 0.08
    rate_limit_deg_s: 200
  planar_chain: [2, 3, 4]   # parallel axes: a link's pitch is the sum of these joints below it
  sensors:                  # the sensor angle on `axis` reads zero_deg + sign * link pitch
    upper_arm: {link: 2, axis: roll, sign: 1, zero_deg: 0.0}
    forearm:   {link: 3, axis: roll, sign: 1, zero_deg: 0.0}
    hand:      {link: 4, axis: roll, sign: 1, zero_deg: 0.0}
  sensor_rate_hz: 100
  sensor_timeout_s: 0.25
  startup_timeout_s: 3.0
  lead_in_s: 1.0           # hold the start pose first: the MPC learns the servo offsets
  targets:                  # joints 1..6 in deg, each held hold_s seconds
    - {pose_deg: [0, 30, -30, 25, 0, 0], hold_s: 1.0}
    - {pose_deg: [0, 5, 0, -5, 0, 0], hold_s: 1.0}
    - {pose_deg: [20, -25, 35, -20, 10, 20], hold_s: 1.0}
    - {pose_deg: [0, 0, 0, 0, 0, 0], hold_s: 1.0}
  strategy: hierarchical
  mpc:
    np: 25
    nc: 5
    q_weight: 1.0
    r_weight: 0.001
    speed_weight: 30.0      # penalises predicted speed: the plan decelerates before the target
    bias_gain: 0.1          # per period, learned while the model is at rest
    # a servo model from `hw identify` (motor lag, dead time, deadband) is used as it is:
    # the MPC then predicts with the identified servo (docs/hardware.md), its set point boxed
    # along each segment's path (no chatter by construction):
    path_margin_deg: 1.0    # at most this beyond the segment's start and target set points
    path_back_deg: 4.5      # and never backing off by more than this (braking a laggy servo)
  guard:                    # safety stop (exit 9) on set-point chatter; summary 'setpoints' in every run
    max_reversal_deg: 10.0
    max_excursion_deg: 10.0
  emulator:                 # `flexctl hw emulate`: deliberately not the controller's model
    servo_gain_1_s: 13.0    # model says 1 / 0.08 s = 12.5
    motor_lag_s: 0.045      # unmodelled inertia: a loaded hobby servo overshoots a step
    rate_limit_deg_s: 220   # model says 200
    deadband_deg: 0.3
    centre_error_us: [4, 9, -8, 7, -5, 3]
    scale_error: [0.01, -0.02, 0.015, 0.02, 0.0, -0.01]
    gravity_sag_deg: [0, 1.0, 0.6, 0.3, 0, 0]
    sensor_noise_deg: 0.05
    sensor_latency_s: 0.01
    seed: 0
