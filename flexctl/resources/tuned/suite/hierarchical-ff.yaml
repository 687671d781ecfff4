# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: hierarchical-ff
overrides:
  control.pd.w_rad_s: 45.82638910835041
  control.pd.zeta: 1.5677578600032656
  control.mpc.r_weight: 0.016624552371700616
  control.mpc_ff.torque_walk_std_nm: 0.0949103022094755
  control.mpc_ff.process_accel_std_rad_s2: 0.14003158415629116
