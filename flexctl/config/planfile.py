"""Read a ``plan.json`` written by ``flexctl plan`` (a config's ``sim.target.kind: plan_file``).

Reading the file belongs to the config layer: like a YAML config it is user input
turned into validated numbers in one place; the trajectory is rebuilt from them
by the caller.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from flexctl.config.loader import read_bounded
from flexctl.errors import InputError

__all__ = ["read_plan_file", "MAX_PLAN_BYTES"]

MAX_PLAN_BYTES = 50_000_000
"""A plan.json larger than this is refused before it is parsed."""


def read_plan_file(path: str | os.PathLike) -> dict[str, Any]:
    """The plan's fields, with ``waypoints_rad`` (4, n) and ``times_s`` (3,) as float arrays.

    Raises
    ------
    InputError
        Missing, unreadable, over-large or malformed file, or waypoints/times of the wrong shape.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"plan file {p} not found (write one with `flexctl plan CONFIG --out DIR`)")
    raw = read_bounded(p, MAX_PLAN_BYTES, lambda problem: InputError(f"plan file {p}: {problem}"),
                       what="a plan.json", hint="not a flexctl plan.json?")
    try:
        data = json.loads(raw.decode("utf-8"))
        wp = np.asarray(data["waypoints_rad"], dtype=float)
        times = np.asarray(data["times_s"], dtype=float)
    except (ValueError, KeyError, TypeError, RecursionError) as exc:
        raise InputError(f"plan file {p} is not a flexctl plan.json: {type(exc).__name__}: "
                         f"{str(exc)[:200]}") from None
    if wp.ndim != 2 or wp.shape[0] != 4 or times.shape != (3,):
        raise InputError(f"plan file {p}: expected waypoints_rad of shape (4, n) and times_s of 3 numbers, "
                         f"got shapes {wp.shape} and {times.shape}")
    if not (np.all(np.isfinite(wp)) and np.all(np.isfinite(times)) and np.all(times > 0)):
        raise InputError(f"plan file {p}: waypoints and times must be finite and the times positive")
    return {**data, "waypoints_rad": wp, "times_s": times}
