# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: torque-feedback
overrides:
  control.pd.w_rad_s: 55.12293019616881
  control.pd.zeta: 0.7694467457701758
  control.baselines.torque_feedback_gain: 0.0391468351933395
