# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: hierarchical
overrides:
  control.pd.w_rad_s: 31.30602877740767
  control.pd.zeta: 1.5727840495586292
  control.mpc.r_weight: 0.0025766385746135885
  control.mpc.estimator.process_accel_std_rad_s2: 0.21558550293427453
