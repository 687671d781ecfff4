"""``flexctl bench``: the performance figures in one table, with their targets and the machine they ran on."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import OutOpt, OverwriteOpt, SetOpt, compile_notice, fmt, load, resolve_out, table
from flexctl.errors import InputError


def machine_info() -> dict:
    """What the figures were measured on."""
    from importlib.metadata import PackageNotFoundError, version

    import numpy as np

    try:
        numba_version = version("numba")
    except PackageNotFoundError:
        numba_version = None
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"platform": platform.platform(), "machine": platform.machine(), "cpu": cpu,
            "cpu_count": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba_version, "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None}


def _timed_process(args: list[str]) -> tuple[float, float]:
    """Wall and CPU time (s; user + system) of ``python -m flexctl ARGS`` as a fresh process (start-up included)."""
    import resource  # POSIX only, like the rest of bench's process timing

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "flexctl", *args], capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise InputError(f"bench: `flexctl {' '.join(args)}` failed with exit code {proc.returncode}: "
                         f"{proc.stderr.strip()[-400:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def process_rows(config: Path, sim_time_s: float, repeats: int, sets: list[str] | None = None) -> list[dict]:
    """Whole-process figures: ``flexctl --version``, ``--help`` and ``flexctl simulate CONFIG -q`` per strategy.

    Each is the best wall time of ``repeats`` fresh processes; the note adds the median and
    the CPU time (user + system) of the best run, which other load on the machine changes less.
    """
    import numpy as np

    from flexctl.experiments.bench import bench_row

    def timed(args: list[str], out: Path | None = None) -> tuple[float, str]:
        runs = [_timed_process(args + ([] if out is None else ["-o", str(out / str(i))])) for i in range(repeats)]
        walls = [w for w, _ in runs]
        best = min(range(repeats), key=lambda i: walls[i])
        return walls[best], (f"best of {repeats}, median {np.median(walls):.3f} s, "
                             f"cpu {runs[best][1]:.3f} s")

    rows = []
    for flag in ("--version", "--help"):
        wall, note = timed([flag])
        rows.append(bench_row(f"start-up: flexctl {flag} (whole process)", wall, "s", note, "startup"))
    with tempfile.TemporaryDirectory(prefix="flexctl-bench-") as tmp:
        for strategy in ("pd", "hierarchical"):
            wall, note = timed(["simulate", str(config), "-q", "--strategy", strategy,
                                *[f"--set={s}" for s in sets or ()]], Path(tmp) / strategy)
            rows.append(bench_row(f"whole process: flexctl simulate -q --strategy {strategy}",
                                  sim_time_s / wall, "x real time", f"wall {wall:.3f} s incl. start-up ({note})",
                                  f"{strategy}_process"))
    return rows


MAX_BENCH_BYTES = 10_000_000
"""A ``bench.json`` to compare with is read up to this many bytes (more is refused)."""


def _read_bench(path: Path) -> list[dict]:
    """Rows of an earlier ``bench.json`` (its folder or the file)."""
    from flexctl.config.loader import read_bounded

    f = path / "bench.json" if path.is_dir() else path
    raw = read_bounded(f, MAX_BENCH_BYTES, lambda problem: InputError(f"--compare {path}: {problem}"),
                       what="a bench.json")
    try:
        rows = json.loads(raw.decode("utf-8"))["rows"]
        if not all(isinstance(r, dict) and "name" in r and "value" in r for r in rows):
            raise ValueError("a row lacks name or value")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--compare {path}: not a readable bench.json written by `flexctl bench` "
                         f"({type(exc).__name__}: {exc})") from None
    return rows


def _met(r: dict) -> str:
    return "" if r.get("met") is None else ("yes" if r["met"] else "NO")


@app.command()
def bench(
    config: Optional[Path] = typer.Argument(None, help="Config whose scenario is timed (default: the "
                                                      "packaged paper.yaml, as `flexctl init` writes it).",
                                            show_default=False),
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    repeats: int = typer.Option(3, "--repeats", min=1, max=100, help="Repeats per figure (the best is kept)."),
    compare: Path = typer.Option(None, "--compare", help="An earlier bench.json (or its folder): show each "
                                 "figure beside it as a ratio now / before.", show_default=False),
    processes: bool = typer.Option(True, "--processes/--no-processes",
                                   help="Also time whole processes (start-up, `simulate -q` per strategy)."),
    suite: int = typer.Option(8, "--suite-scenarios", min=0, max=1000,
                              help="Test scenarios of the packaged suite.yaml for the suite figures (0: skip)."),
    sets: list[str] = SetOpt,
) -> None:
    """Measure speed: planning, plant step, PD and hierarchical runs, MPC step times, whole processes."""
    from flexctl.config.schema import config_mapping
    from flexctl.experiments.bench import bench_planning, bench_simulation, bench_suite, compare_rows, simulated_time_s
    from flexctl.io.results import Manifest, staged_run_dir, write_csv, write_json
    from flexctl.resources import example_config

    before = None if compare is None else _read_bench(compare)
    config = config if config is not None else example_config("paper.yaml")
    cfg = load(config, sets)
    compile_notice()
    folder = resolve_out(out, "bench")
    rows = []
    with console.status("benchmarking") as status:
        rows += bench_planning(cfg, repeats=repeats, progress=lambda m: status.update(f"bench: {m}"))
        rows += bench_simulation(cfg, repeats=repeats, progress=lambda m: status.update(f"bench: {m}"))
        if processes:
            status.update("bench: whole processes")
            rows += process_rows(config, simulated_time_s(cfg), repeats, sets)
        if suite:
            suite_cfg = example_config("suite.yaml")
            rows += bench_suite(config_mapping(suite_cfg), str(suite_cfg), scenarios=suite,
                                progress=lambda m: status.update(f"bench: {m}"))
    info = machine_info()
    cmp_rows = None if before is None else compare_rows(before, rows)
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        doc = {"machine": info, "rows": rows}
        if cmp_rows is not None:
            doc["compare"] = {"file": str(compare), "rows": cmp_rows}
        write_json(stage / "bench.json", doc)
        write_csv(stage / "bench.csv", ["name", "value", "unit", "target", "met", "note"],
                  [[r["name"], r["value"], r["unit"], r["target"] or "", _met(r), r["note"]] for r in rows])
        Manifest.for_config("bench", cfg, extra={"machine": info}).finish().write(stage)
    load_avg = fmt(info["load_average"][0]) if info["load_average"] else "?"
    console.print(table("flexctl bench", ["figure", "value", "unit", "target", "met", "note"],
                        [[r["name"], fmt(r["value"]), r["unit"], r["target"] or "", _met(r), r["note"]] for r in rows],
                        caption=f"{info['cpu']} ({info['cpu_count']} cores), Python {info['python']}, "
                                f"numpy {info['numpy']}, numba {info['numba']}, load {load_avg}"))
    if cmp_rows is not None:
        console.print(table(f"now vs {compare}", ["figure", "unit", "before", "now", "now / before", "better"],
                            [[r["name"], r["unit"], "" if r["before"] is None else fmt(r["before"]), fmt(r["now"]),
                              "" if r["ratio"] is None else f"{r['ratio']:.3g}",
                              "" if r["better"] is None else ("yes" if r["better"] else "no")] for r in cmp_rows]))
    say(f"results in {folder}")
