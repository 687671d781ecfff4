# flexctl tune: best values on the train split (50 scenarios, 50 trials, seed 0, pruned)
strategy: hierarchical-ff
overrides:
  control.mpc_ff.speed_offsets: true
  control.pd.w_rad_s: 49.73457801569631
  control.pd.zeta: 1.5321237414333904
  control.mpc.r_weight: 0.035417353260492244
  control.mpc_ff.torque_walk_std_nm: 0.07127640142596134
  control.mpc_ff.process_accel_std_rad_s2: 0.025874503678960402
  control.mpc_ff.speed_offset_walk_std_rad_s: 0.00039876871194335017
