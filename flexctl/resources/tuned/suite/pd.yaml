# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: pd
overrides:
  control.pd.w_rad_s: 79.43475529597151
  control.pd.zeta: 0.5231624917852751
