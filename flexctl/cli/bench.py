"""``flexctl bench``: the performance figures in one table, with the machine they ran on."""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Optional

import typer

from flexctl.cli.app import app, console, say
from flexctl.cli.common import OutOpt, OverwriteOpt, SetOpt, fmt, load, resolve_out, table


def machine_info() -> dict:
    """What the figures were measured on."""
    import numpy as np  # noqa: PLC0415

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
            "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None}


@app.command()
def bench(
    config: Optional[Path] = typer.Argument(None, help="Config whose scenario is timed (default: the "
                                                      "packaged paper.yaml, as `flexctl init` writes it).",
                                            show_default=False),
    out: Path = OutOpt,
    overwrite: bool = OverwriteOpt,
    repeats: int = typer.Option(3, "--repeats", min=1, max=100, help="Repeats per figure (the best is kept)."),
    sets: list[str] = SetOpt,
) -> None:
    """Measure speed: planning, plant step, PD and hierarchical runs, MPC step times."""
    from flexctl.experiments.bench import bench_planning, bench_simulation  # noqa: PLC0415
    from flexctl.io.results import Manifest, staged_run_dir, write_csv, write_json  # noqa: PLC0415
    from flexctl.resources import example_config  # noqa: PLC0415

    cfg = load(config if config is not None else example_config("paper.yaml"), sets)
    folder = resolve_out(out, "bench")
    rows = []
    with console.status("benchmarking") as status:
        rows += bench_planning(cfg, repeats=repeats, progress=lambda m: status.update(f"bench: {m}"))
        rows += bench_simulation(cfg, repeats=repeats, progress=lambda m: status.update(f"bench: {m}"))
    info = machine_info()
    with staged_run_dir(folder, overwrite=overwrite) as stage:
        write_json(stage / "bench.json", {"machine": info, "rows": rows})
        write_csv(stage / "bench.csv", ["name", "value", "unit", "target", "note"],
                  [[r["name"], r["value"], r["unit"], r["target"] or "", r["note"]] for r in rows])
        Manifest.for_config("bench", cfg, extra={"machine": info}).finish().write(stage)
    console.print(table("flexctl bench", ["figure", "value", "unit", "target", "note"],
                        [[r["name"], fmt(r["value"]), r["unit"], r["target"] or "", r["note"]] for r in rows],
                        caption=f"{info['cpu']} ({info['cpu_count']} cores), Python {info['python']}, "
                                f"numpy {info['numpy']}, load {fmt(info['load_average'][0]) if info['load_average'] else '?'}"))
    say(f"results in {folder}")
