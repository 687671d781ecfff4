# flexctl tune: best values on the train split (20 scenarios, 8 trials, seed 0)
strategy: pd
overrides:
  control.pd.w_rad_s: 74.17784119226037
  control.pd.zeta: 1.0751622782386665
