# flexctl tune: best values on the train split (20 scenarios, 8 trials, seed 0)
strategy: hierarchical
overrides:
  control.pd.w_rad_s: 10.429392986709855
  control.pd.zeta: 1.748929768321907
  control.mpc.r_weight: 0.01296065659727973
  control.mpc.estimator.process_accel_std_rad_s2: 2.0370723270831155
