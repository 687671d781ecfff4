"""``flexctl clean``: remove the staging folders that killed runs left behind (nothing else)."""

from __future__ import annotations

from pathlib import Path

import typer

from flexctl.cli.app import app, say
from flexctl.cli.common import shown_text
from flexctl.errors import InputError


@app.command()
def clean(
    folder: Path = typer.Argument(Path("results/runs"), help="Where to look (and in its subfolders, 4 levels "
                                                             "deep); default results/runs."),
    dry_run: bool = typer.Option(False, "--dry-run", "-n", help="Only list what would be removed."),
) -> None:
    """Remove the staging folders (.NAME.*.partial) of killed flexctl runs under DIR; nothing else is touched.

    A run stages its results in a hidden `.NAME.RANDOM.partial` folder and moves it into
    place when it ends. A run killed with SIGKILL (or a power cut) leaves that folder
    behind; the next run names it. Only folders holding flexctl's staging marker whose
    process is gone are removed: never a user's file, never a running run's stage. A
    multi-run command can take over their finished runs with --resume --out DIR first.
    """
    from flexctl.io.results import clean_partials, stale_partials

    if not folder.is_dir():
        raise InputError(f"DIR: {shown_text(str(folder))} is not a folder")
    if dry_run:
        import os

        found = [p for d, _, _ in os.walk(folder) for p in stale_partials(d)]
        for p in found:
            say(f"would remove {shown_text(str(p))}")
        say(f"{len(found)} staging folder(s) of killed runs under {shown_text(str(folder))}")
        return
    removed = clean_partials(folder)
    for p in removed:
        say(f"removed {shown_text(str(p))}")
    say(f"removed {len(removed)} staging folder(s) of killed runs under {shown_text(str(folder))}")
