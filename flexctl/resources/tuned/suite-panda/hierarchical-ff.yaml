# flexctl tune: best values on the train split (20 scenarios, 20 trials, seed 0, pruned)
strategy: hierarchical-ff
overrides:
  control.mpc_ff.speed_offsets: true
  control.pd.w_rad_s: 36.86272334833768
  control.pd.zeta: 1.4404007321169559
  control.mpc.r_weight: 0.030269513309646504
  control.mpc_ff.torque_walk_std_nm: 0.022848240058105103
  control.mpc_ff.process_accel_std_rad_s2: 0.037653124689500064
  control.mpc_ff.speed_offset_walk_std_rad_s: 1.4831595190677642e-05
