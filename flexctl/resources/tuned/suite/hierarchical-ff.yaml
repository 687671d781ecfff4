# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: hierarchical-ff
overrides:
  control.pd.w_rad_s: 42.25022747896461
  control.pd.zeta: 1.519720000289646
  control.mpc.r_weight: 0.017581676100240196
  control.mpc_ff.torque_walk_std_nm: 0.08879287290073984
  control.mpc_ff.process_accel_std_rad_s2: 0.07611491124941996
