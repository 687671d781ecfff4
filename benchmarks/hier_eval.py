"""Held-out evaluation of the hierarchy around the feed-forward (``hierarchical-ff``), off the paper's trajectory.

Three reachable trajectories of the paper arm other than the paper's (other waypoints, planned with the
exact time optimum, a 2 s hold after the motion: ``sim.k_max`` past the trajectory's end, where the
target holds its last point) x the failure cases of the issue "Does it generalise?": measurement noise
(seeds), motor inertia 1.5x / 0.7x, stiffness 0.5x / 2x / 2.5x / 3x, spring damping 50 N m s/rad,
compute delay 10 / 20 ms, encoders 1024 / 4096 / 65536 counts, link mass 1.2x, a torque pulse.
Per case and trajectory it prints the terminal SSE (mm^2) of each strategy and the ratio to
``feedforward``, and the error left at the end of the hold (mm).

Usage (from the worktree root)::

    PYTHONPATH=$PWD python benchmarks/hier_eval.py [--strategies a,b,c] [--seeds 10] [--only CASE,...]
        [--trajectories 0,1,2] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from flexctl.config.plant import PlantConfig
from flexctl.config.schema import load_config
from flexctl.errors import SimulationError
from flexctl.experiments.cases import case_setup, run_case
from flexctl.experiments.planning import plan_from_config, target_from_plan
from flexctl.experiments.scenario import build_scenario, simulated_plant

HOLD_S = 2.0

# other motions of the paper arm (deg; start, two via points, end), inside the PUMA-560 joint ranges
TRAJECTORIES = (
    [[0, 0, 0, 0, 0, 0], [20, -15, 10, 30, 20, -30], [45, -30, 25, 60, 35, -60], [60, -40, 30, 90, 45, -90]],
    [[10, 20, -20, 0, 10, 0], [-10, 5, -5, -40, -20, 40], [-30, -10, 15, -70, -30, 80], [-40, -20, 30, -100, -40, 120]],
    [[0, -10, 10, 20, 0, 0], [15, 10, -10, 0, 15, 20], [5, 25, -25, -20, 30, 45], [-10, 30, -35, -30, 20, 60]],
)

# name -> (plant: overrides, cases applied, case overrides)
CASES: dict[str, tuple[dict, tuple[str, ...], list[str]]] = {
    "nominal": ({}, (), []),
    "noise": ({}, ("noise",), []),
    "motor_inertia_1.5": ({"motor_inertia_scale": 1.5}, (), []),
    "motor_inertia_0.7": ({"motor_inertia_scale": 0.7}, (), []),
    "stiffness_0.5": ({"stiffness_scale": 0.5}, (), []),
    "stiffness_2": ({"stiffness_scale": 2.0}, (), []),
    "stiffness_2.5": ({"stiffness_scale": 2.5}, (), []),
    "stiffness_3": ({"stiffness_scale": 3.0}, (), []),
    "spring_damping_50": ({"spring_damping_nm_s_rad": 50.0}, (), []),
    "delay_10ms": ({}, ("compute_delay",), ["cases.compute_delay.delay_s=0.01"]),
    "delay_20ms": ({}, ("compute_delay",), ["cases.compute_delay.delay_s=0.02"]),
    "encoder_1024": ({}, ("encoder",), ["cases.encoder.counts_per_rev=1024"]),
    "encoder_4096": ({}, ("encoder",), ["cases.encoder.counts_per_rev=4096"]),
    "encoder_65536": ({}, ("encoder",), ["cases.encoder.counts_per_rev=65536"]),
    "link_mass_1.2": ({"link_mass_scale": 1.2}, (), []),
    "torque_pulse": ({}, ("external_torque",), ["cases.external_torque.start_s=1.0"]),
}


_PLANS: dict = {}


def scenario(traj_index: int, extra: list[str]):
    """The scenario of trajectory ``traj_index`` (exact optimum, 2 s hold) with ``extra`` overrides."""
    w = json.dumps(TRAJECTORIES[traj_index])
    base = load_config("configs/paper.yaml", [f"plan.waypoints_deg={w}", "plan.method=exact",
                                               "plan.mode=sync", *extra])
    if traj_index not in _PLANS:
        _PLANS[traj_index] = target_from_plan(plan_from_config(base))
    traj, source = _PLANS[traj_index]
    cfg = load_config("configs/paper.yaml", [f"plan.waypoints_deg={w}", "plan.method=exact", "plan.mode=sync",
                                              f"sim.k_max={math.ceil((traj.duration_s + HOLD_S) / base.sim.dt_s)}",
                                              *extra])
    return build_scenario(cfg, traj, target_source=source)


def run(sc, case: str, strategies: list[str], seed: int | None = None) -> dict[str, dict]:
    plant_upd, names, _ = CASES[case]
    if plant_upd:
        pc = PlantConfig.model_validate({**sc.cfg.plant.model_dump(), **plant_upd})
        sc = dataclasses.replace(sc, cfg=sc.cfg.model_copy(update={"plant": pc}),
                                 true_plant=simulated_plant(pc, sc.model, sc.plant))
    setup = case_setup(sc.cfg, list(names) or ["external_torque"], sc.model.n, noise_seed=seed)
    if not names:
        setup = dataclasses.replace(setup, names=(), conditions=dataclasses.replace(setup.conditions, events=()))
    out = {}
    for name in strategies:
        try:
            res = run_case(sc, setup, [name])[name]
        except SimulationError:
            out[name] = {"sse": float("inf"), "end_mm": float("inf"), "peak_mm": float("inf")}
            continue
        err = np.linalg.norm(res.terminal_mm - res.target_terminal_mm, axis=1)
        out[name] = {"sse": float(res.metrics["terminal_sse_mm2"]), "end_mm": float(err[-1]),
                     "peak_mm": float(err.max()),
                     "step_ms": res.strategy_stats.get("mpc", {}).get("step_time_median_ms")}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategies", default="hierarchical-ff,hierarchical-ff-v1,feedforward")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--only", default="")
    ap.add_argument("--trajectories", default="0,1,2")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    strategies = a.strategies.split(",")
    cases = a.only.split(",") if a.only else list(CASES)
    rows = []
    for ti in map(int, a.trajectories.split(",")):
        for case in cases:
            extra = CASES[case][2]
            sc = scenario(ti, extra)
            seeds = range(a.seeds) if case == "noise" else [None]
            t0 = time.perf_counter()
            per = [run(sc, case, strategies, s) for s in seeds]
            res = {n: {k: float(np.mean([p[n][k] for p in per])) if k != "step_ms" else per[0][n][k]
                       for k in per[0][n]} for n in strategies}
            ff = res.get("feedforward", {}).get("sse")
            worst = {n: max(p[n]["sse"] / p["feedforward"]["sse"] for p in per) if ff else None for n in strategies}
            rows.append({"trajectory": ti, "case": case, "results": res, "worst_ratio_ff": worst})
            cells = "  ".join(f"{n}={res[n]['sse']:.4g}" + (f" ({res[n]['sse'] / ff:.2f}x)" if ff else "")
                              + f" end={res[n]['end_mm']:.2g}" for n in strategies)
            print(f"T{ti} {case:18s} {cells}  [{time.perf_counter() - t0:.0f}s]", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
