# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: feedforward
overrides:
  control.pd.w_rad_s: 76.77694901084102
  control.pd.zeta: 1.2435985927967752
