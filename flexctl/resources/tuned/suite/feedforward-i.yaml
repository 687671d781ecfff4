# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: feedforward-i
overrides:
  control.pd.w_rad_s: 79.5053414634203
  control.pd.zeta: 1.3868125203436885
  control.baselines.integral_gain_per_s: 16.2611045820465
