# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: hierarchical-ff
overrides:
  control.pd.w_rad_s: 53.63879089984853
  control.pd.zeta: 1.2414843105914912
  control.mpc.r_weight: 0.026396295509113602
  control.mpc_ff.torque_walk_std_nm: 0.012573676472754085
  control.mpc_ff.process_accel_std_rad_s2: 0.024721207957603165
