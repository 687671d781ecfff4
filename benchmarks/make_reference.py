"""Regenerate flexctl/resources/reference/paper_pd_reference.npz (package data): the full paper PD run by solve_ivp (DOP853, rtol 1e-10).

Usage: python benchmarks/make_reference.py [--k-end K]
Takes several minutes (about 1e6 right-hand-side evaluations). The test suite checks
the stored run against a live solve_ivp segment and its fingerprint against the model.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from flexctl.config.schema import load_config
from flexctl.experiments.scenario import build_scenario
from flexctl.sim.ivp_reference import fingerprint, reference_pd_run

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--k-end", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "flexctl" / "resources" / "reference" / "paper_pd_reference.npz")
    args = ap.parse_args()
    sc = build_scenario(load_config(ROOT / "configs" / "paper.yaml"))
    ref = reference_pd_run(sc.plant, sc.gains, sc.target.evaluate, sc.settings, k_end=args.k_end,
                           progress=lambda k, K: print(f"\r{k}/{K}", end="", flush=True) if k % 10 == 0 else None)
    print()
    fp = fingerprint(sc.plant, sc.gains, ref["set_points"], sc.settings)
    np.savez_compressed(args.out, states=ref["states"], set_points=ref["set_points"], nfev=ref["nfev"],
                        wall_time_s=ref["wall_time_s"], rtol=ref["rtol"], atol=ref["atol"],
                        method=ref["method"], fingerprint=fp)
    print(f"wrote {args.out}: {ref['k_end']} samples, {ref['nfev']} rhs evaluations, "
          f"{ref['wall_time_s']:.1f} s, fingerprint {fp}")


if __name__ == "__main__":
    main()
