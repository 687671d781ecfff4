# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: pd-gravity
overrides:
  control.pd.w_rad_s: 78.8882735798228
  control.pd.zeta: 0.5092461193819416
