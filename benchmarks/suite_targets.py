"""The hierarchy's targets on a finished suite folder (docs/control.md, "Do no harm").

    python benchmarks/suite_targets.py RUN_DIR [--strategy hierarchical-ff] [--reference feedforward]

Reads ``scenarios.csv`` of a ``flexctl suite`` run and prints, for the strategy: divergences;
its worst ratio to ``--reference`` and the scenarios above 1.2x; its median ratio to the best
baseline (every strategy registered as ``baseline`` in the run, defaults and tuned), the share
within 1.2x of it and, per scenario tag, how many scenarios are above 1.2x of it; the error at the end of the hold against the reference's on every scenario;
and that error on the scenarios with exact sensing and no persisting disturbance (target 0.01 mm).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--strategy", default="hierarchical-ff")
    ap.add_argument("--reference", default="feedforward")
    ap.add_argument("--eps", type=float, default=1e-4)
    a = ap.parse_args()
    from flexctl.experiments.strategies import strategy_spec
    from flexctl.experiments.suite import EXACT_TAGS

    rows = list(csv.DictReader(open(a.run_dir / "scenarios.csv", encoding="utf-8")))
    by: dict[str, dict[str, dict]] = {}
    for r in rows:
        by.setdefault(r["scenario"], {})[r["strategy"]] = r
    labels = sorted({r["strategy"] for r in rows})
    baselines = [s for s in labels if strategy_spec(s.split("+")[0]).family == "baseline"]

    def cost(r: dict) -> float:
        return float(r["terminal_sse_mm2"]) if r["status"] == "ok" else math.inf

    s, ref = a.strategy, a.reference
    div = [p for p, c in by.items() if c[s]["status"] != "ok"]
    vs_ref = {p: (cost(c[s]) + a.eps) / (cost(c[ref]) + a.eps) for p, c in by.items()}
    vs_best = np.array([(cost(c[s]) + a.eps) / (min(cost(c[b]) for b in baselines) + a.eps) for c in by.values()])
    worse_settle = [p for p, c in by.items() if c[s]["status"] == "ok" and
                    float(c[s]["final_error_mm"]) > float(c[ref]["final_error_mm"]) * 1.0 + 1e-12]
    exact = [p for p, c in by.items() if set(c[s]["tags"].split()) <= EXACT_TAGS]
    ring = [p for p in exact if by[p][s]["status"] != "ok" or float(by[p][s]["final_error_mm"]) >= 0.01]
    above = sorted(((v, p) for p, v in vs_ref.items() if v > 1.2), reverse=True)
    by_tag: dict[str, list[int]] = {}  # tag: [scenarios above 1.2x the best baseline, scenarios]
    for c, v in zip(by.values(), vs_best):
        for tag in c[s]["tags"].split() or ["clean"]:
            by_tag.setdefault(tag, [0, 0])[1] += 1
            by_tag[tag][0] += int(v > 1.2)
    out = {
        "scenarios": len(by), "strategy": s, "reference": ref, "baselines": baselines,
        "diverged": div,
        "vs_reference_worst": max(vs_ref.values()), "vs_reference_above_1_2": [[p, v] for v, p in above],
        "vs_best_baseline_median": float(np.median(vs_best)),
        "vs_best_baseline_within_1_2": float(np.mean(vs_best <= 1.2)),
        "vs_best_baseline_above_1_2_by_tag": dict(sorted(by_tag.items())),
        "settle_worse_than_reference": len(worse_settle),
        "exact_scenarios": len(exact), "exact_final_error_ge_0_01_mm": ring,
        "exact_final_error_max_mm": max((float(by[p][s]["final_error_mm"]) for p in exact
                                         if by[p][s]["status"] == "ok"), default=None),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
