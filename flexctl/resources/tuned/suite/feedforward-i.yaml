# flexctl tune: best values on the train split (30 scenarios, 20 trials, seed 0)
strategy: feedforward-i
overrides:
  control.pd.w_rad_s: 49.56694725396514
  control.pd.zeta: 1.1362128623446763
  control.baselines.integral_gain_per_s: 4.69073605792803
