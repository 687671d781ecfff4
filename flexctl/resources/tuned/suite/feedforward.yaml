# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: feedforward
overrides:
  control.pd.w_rad_s: 79.60043148790052
  control.pd.zeta: 1.9897933859289567
