"""``reproduce --check``: compare a fresh reproduction with the committed one, within stated tolerances.

Every JSON file of the committed folder must exist in the fresh one with the same
structure; numbers must agree within the tolerance of their section; timing and
machine fields are ignored (they measure the machine, not the result). Figures
and the report must exist (their pixels and wording are not compared).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["TOLERANCES", "IGNORED_KEYS", "Mismatch", "compare_trees"]

# (relative, absolute[, coarse]) tolerance per top-level folder of results/paper; with ``coarse``,
# two numbers both at or beyond it in size (or not finite) need only agree within a factor COARSE_FACTOR
TOLERANCES: dict[str, tuple[float, ...]] = {
    "planning": (1e-6, 1e-9),
    "table6": (1e-6, 1e-9),
    "noise": (1e-6, 1e-9),
    "disturbance": (1e-6, 1e-9),
    "sweep": (1e-6, 1e-9),
    "study": (1e-6, 1e-9),
    # deterministic too, but the diverging runs of the paper's hierarchy (stiffness 0.5x, 2x) grow
    # oscillations to hundreds of mm, which amplifies last-bit differences between CPUs
    "robustness": (1e-4, 1e-9),
    "integrator": (1e-3, 1e-12),
    # the bench runs in real time against the emulator on pseudo-terminals: scheduling
    # jitter changes the sampled curves, so only coarse agreement is required
    "bench": (0.5, 0.2),
    # held-out suites: in the encoder scenarios an angle on a count boundary turns a last-bit
    # difference between CPUs into a different count, and the run then differs by up to 40 % in
    # SSE (the other scenarios agree to 1e-9); the paper's hierarchy diverges on a fifth of them,
    # where the sizes are chaos. Between two machines the statistics over 100 scenarios moved by
    # up to 4 %, a family's median over a dozen by up to 16 %, a share by a scenario or two (0.01
    # each); ratios and SSEs of 1e3 and more (runs far behind the best, or diverged) only agree in
    # order of magnitude (docs/suite.md, "Reproducing the suites on another machine")
    "generalisation": (0.25, 0.02, 1e3),
    "": (1e-6, 1e-9),
}
COARSE_FACTOR = 10.0
SECTION_KEYS: dict[str, set[str]] = {"generalisation": {"summary", "by_family"}}
"""Where a section's tolerance applies only to some top-level keys of its files (the statistics);
the rest (the scenarios drawn, the strategies and their tuned values) is compared at the default."""
IGNORED_KEYS = {
    "wall_time_s", "realtime_factor", "runtime_s", "duration_s", "start_time", "end_time", "git_commit",
    "step_time_median_ms", "step_time_p99_ms", "step_time_max_ms", "model_time_median_ms",
    "clarabel_solve_time_median_ms", "clarabel_share_of_step", "condense_time_median_ms",
    "estimate_and_model_time_median_ms", "step_time_includes", "model_table_s", "platform", "machine", "processor",
    "cpu_count", "python", "numpy", "load_average", "flexctl_version", "config_file", "overruns",
    "loop_time_p99_ms", "loop_time_median_ms", "runtime_median_s", "runtime_max_s", "runtime_mean_s",
    "n_evaluations", "evaluations",  # search effort: sensitive to rounding, not a result
}
SKIP_FILES = {"manifest.json"}
SKIP_DIRS = {("bench", "full")}


def bench_headline(summaries: dict[str, dict], joints: tuple[int, ...] = (2, 3, 4)) -> dict:
    """What ``--check`` compares of the real-time bench run: status and the sensed joints' step metrics.

    Also records whether the hierarchy overshoots less than PD on every sensed joint (the
    paper's qualitative claim), which must not change.
    """
    out: dict = {}
    for strat, s in summaries.items():
        js = {str(j["joint"]): {k: j.get(k) for k in ("overshoot_pct_max", "rise_time_s_mean",
                                                      "settling_time_s_max", "steady_state_error_deg_max_abs")}
              for j in s["joints"] if j["joint"] in joints}
        out[strat] = {"status": s["status"], "periods": s["periods"], "joints": js}
    if {"pd", "hierarchical"} <= set(out):
        out["hierarchical_overshoots_less_on_every_sensed_joint"] = all(
            (out["hierarchical"]["joints"][str(j)]["overshoot_pct_max"] or 0.0)
            < (out["pd"]["joints"][str(j)]["overshoot_pct_max"] or 0.0) for j in joints)
    return out


@dataclass(frozen=True)
class Mismatch:
    file: str
    path: str
    committed: Any
    fresh: Any
    why: str

    def __str__(self) -> str:
        return f"{self.file}: {self.path}: committed {self.committed!r}, fresh {self.fresh!r} ({self.why})"


def _beyond(x: Any, coarse: float) -> bool:
    return x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)
                         and (not math.isfinite(x) or abs(x) >= coarse))


def _cmp(a: Any, b: Any, path: str, tol: tuple[float, ...], out: list[tuple[str, Any, Any, str]]) -> None:
    rtol, atol, *rest = tol
    coarse = rest[0] if rest else None
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a:
            if k in IGNORED_KEYS:
                continue
            if k not in b:
                out.append((f"{path}.{k}", a[k], None, "missing in the fresh result"))
                continue
            _cmp(a[k], b[k], f"{path}.{k}", tol, out)
        return
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append((path, f"{len(a)} items", f"{len(b)} items", "different length"))
            return
        for i, (x, y) in enumerate(zip(a, b)):
            _cmp(x, y, f"{path}[{i}]", tol, out)
        return
    if coarse is not None and _beyond(a, coarse) and _beyond(b, coarse):
        sizes = [abs(x) for x in (a, b) if x is not None and math.isfinite(x)]
        if len(sizes) == 2 and max(sizes) > COARSE_FACTOR * min(sizes):
            out.append((path, a, b, f"differs beyond a factor {COARSE_FACTOR:g} (both beyond {coarse:g})"))
        return
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) or not isinstance(b, (int, float)):
        if a != b:
            out.append((path, a, b, "different value"))
        return
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
        if a != b:
            out.append((path, a, b, "different value"))
        return
    if abs(a - b) > atol + rtol * max(abs(a), abs(b)):
        out.append((path, a, b, f"differs beyond rtol {rtol:g}, atol {atol:g}"))


def compare_trees(committed: Path, fresh: Path, only: set[str] | None = None) -> tuple[list[Mismatch], int]:
    """All mismatches between two reproduction folders, and the number of files compared.

    ``only`` restricts the comparison to those top-level folders (a partial reproduction).
    """
    problems: list[Mismatch] = []
    n = 0
    for f in sorted(committed.rglob("*")):
        if not f.is_file():
            continue
        rel = f.relative_to(committed)
        if only is not None and (len(rel.parts) < 2 or rel.parts[0] not in only):
            continue
        if tuple(rel.parts[:2]) in SKIP_DIRS:
            continue
        g = fresh / rel
        if not g.exists():
            problems.append(Mismatch(str(rel), "", "present", "absent", "not produced by the fresh run"))
            continue
        if f.suffix != ".json" or f.name in SKIP_FILES:
            continue
        n += 1
        section = rel.parts[0] if len(rel.parts) > 1 else ""
        tol = TOLERANCES.get(section, TOLERANCES[""])
        found: list[tuple[str, Any, Any, str]] = []
        a, b = json.loads(f.read_text()), json.loads(g.read_text())
        keys = SECTION_KEYS.get(section)
        if keys is not None and isinstance(a, dict) and isinstance(b, dict):  # the statistics at the section's
            _cmp({k: v for k, v in a.items() if k in keys}, b, "$", tol, found)  # tolerance, the rest exactly
            _cmp({k: v for k, v in a.items() if k not in keys}, b, "$", TOLERANCES[""], found)
        else:
            _cmp(a, b, "$", tol, found)
        problems += [Mismatch(str(rel), p, a, b, w) for p, a, b, w in found]
    return problems, n
