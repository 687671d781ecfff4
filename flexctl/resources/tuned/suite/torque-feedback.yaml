# flexctl tune: best values on the train split (20 scenarios, 12 trials, seed 0)
strategy: torque-feedback
overrides:
  control.pd.w_rad_s: 32.583321624863
  control.pd.zeta: 1.8883949574389916
  control.baselines.torque_feedback_gain: 0.21310817459366083
