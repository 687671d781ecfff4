# flexctl tune: best values on the train split (20 scenarios, 16 trials, seed 0)
strategy: hierarchical-ff
overrides:
  control.pd.w_rad_s: 35.996415595470545
  control.pd.zeta: 1.8152820877971738
  control.mpc.r_weight: 0.0722344751024504
  control.mpc_ff.torque_walk_std_nm: 0.08355696459280071
  control.mpc_ff.process_accel_std_rad_s2: 0.18433476106971264
