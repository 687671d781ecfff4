"""The bench's targets on emulated servo families (docs/hardware.md, "Servo families").

    python benchmarks/family_table.py [--seeds 5] [--families B,slow,0,1,2] [--json out.json]

Per family: :func:`flexctl.hw.family_check.check_family` over seeds 0..N-1 (simulated time),
the share of segments within 0.1 deg and 1 %, the worst error and overshoot, pd's worst
error, the largest reversal and excursion, and whether the true joints stayed inside their
limits. ``B`` is the config's emulator, ``slow`` the slow servo of docs/hardware.md, an
integer the family :func:`flexctl.hw.emulator.draw_servo_family` draws with that seed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from flexctl.config.schema import load_config
from flexctl.hw.emulator import draw_servo_family
from flexctl.hw.family_check import check_family

ROOT = Path(__file__).resolve().parents[1]
SLOW = {"servo_gain_1_s": 6.0, "motor_lag_s": 0.06, "deadband_deg": 0.5, "rate_limit_deg_s": 120.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--families", default="B,slow,0,1,2")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "learm.yaml")
    out = {}
    for fam in args.families.split(","):
        update = {} if fam == "B" else SLOW if fam == "slow" else draw_servo_family(np.random.default_rng(int(fam)))
        em = cfg.hw.emulator.model_copy(update=update)
        t0 = time.perf_counter()
        fc = check_family(cfg.model_copy(update={"hw": cfg.hw.model_copy(update={"emulator": em})}),
                          tuple(range(args.seeds)))
        runs = fc.runs
        ok = sum(r.segments_ok for r in runs)
        seg = sum(r.segments for r in runs)
        worse = sum(r.worst_error_deg > r.pd_worst_error_deg for r in runs)
        print(f"{fam:>5}: {ok}/{seg} ({100 * fc.share_ok:.0f} %; per seed {', '.join(str(r.segments_ok) for r in runs)})"
              f" | worst {max(r.worst_error_deg for r in runs):.3f} deg / {max(r.worst_overshoot_pct for r in runs):.2f} %"
              f" | pd {max(r.pd_worst_error_deg for r in runs):.3f} / {max(r.pd_worst_overshoot_pct for r in runs):.2f}"
              f" (worse on {worse} of {len(runs)})"
              f" | reversal {max(r.largest_reversal_deg for r in runs):.2f} excursion "
              f"{max(r.largest_excursion_deg for r in runs):.2f}"
              f" | inside {all(r.within_limits for r in runs)} | {time.perf_counter() - t0:.0f} s", flush=True)
        out[fam] = fc.to_dict()
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
