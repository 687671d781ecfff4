# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: feedforward-i
overrides:
  control.pd.w_rad_s: 64.8493880367862
  control.pd.zeta: 1.7902721351148674
  control.baselines.integral_gain_per_s: 2.9654004219803487
