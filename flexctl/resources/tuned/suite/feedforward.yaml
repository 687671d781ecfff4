# flexctl tune: best values on the train split (20 scenarios, 12 trials, seed 0)
strategy: feedforward
overrides:
  control.pd.w_rad_s: 76.520962835077
  control.pd.zeta: 1.6987378463250855
