# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: pd
overrides:
  control.pd.w_rad_s: 65.51065167652135
  control.pd.zeta: 0.6031326833123247
