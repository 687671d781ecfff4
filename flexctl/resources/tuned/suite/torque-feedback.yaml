# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: torque-feedback
overrides:
  control.pd.w_rad_s: 74.4406875214108
  control.pd.zeta: 0.7674086796722411
  control.baselines.torque_feedback_gain: 0.004141391794902478
