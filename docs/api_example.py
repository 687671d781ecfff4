"""The first Python API example of the README. Run it where `flexctl init` wrote paper.yaml:

    flexctl init demo && cd demo && python api_example.py
"""

import flexctl

cfg = flexctl.load_config("paper.yaml", overrides=["sim.k_max=100"])  # as --set sim.k_max=100
print("MPC horizon np =", cfg.control.mpc.np)

plan = flexctl.plan(cfg, method="exact")
print(f"exact 3-5-3 segment times {plan.times_s.round(4).tolist()} s, total {plan.total_time_s:.4f} s")

run = flexctl.simulate(cfg, strategy="pd")
print(f"PD: {run.q.shape[0]} samples of {run.q.shape[1]} joint angles (rad), "
      f"terminal SSE {run.metrics['terminal_sse_mm2']:.4g} mm^2")

cmp = flexctl.compare(cfg, strategies=["pd", "hierarchical"])
print(f"hierarchical vs PD terminal SSE: {cmp.improvement_pct('hierarchical')['terminal']:.2f} % lower")
summary = cmp.to_dict()  # JSON-ready: runs, improvement_pct
