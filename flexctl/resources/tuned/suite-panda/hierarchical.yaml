# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: hierarchical
overrides:
  control.pd.w_rad_s: 21.11873911389577
  control.pd.zeta: 1.1555479306990122
  control.mpc.r_weight: 0.006173405204074311
  control.mpc.estimator.process_accel_std_rad_s2: 0.007579602305692358
