"""Upper bounds on everything a config (or ``--set``) can make large, in one place.

Every bound is checked when a config is loaded (``flexctl check`` included), so an
oversized value exits with code 2 naming its field instead of exhausting memory or
time later. The values are generous for the paper study and the LeArm bench; they
are documented here and in docs/conventions.md.

===========================  ==============================================
bound                        what it limits
===========================  ==============================================
``MAX_FILE_BYTES``           a YAML config or robot file, before parsing
``MAX_YAML_DEPTH``           nesting of mappings/lists in a YAML file
``MAX_YAML_NODES``           values in a YAML file after alias expansion
``MAX_INT_DIGITS``           digits of an integer written in YAML
``MAX_STRING_CHARS``         any text value (names, paths, ports)
``MAX_LIST_ITEMS``           any list not bounded more tightly by its schema
``MAX_SAMPLES``              samples of one closed-loop run (``sim.k_max``)
``MAX_SIM_DURATION_S``       simulated time of one run
``MAX_RUN_BYTES``            estimated memory of one closed-loop run
``MAX_PD_UPDATES``           PD updates of one run (samples x ``pd_substeps``)
``MAX_DURATION_S``           any configured duration (hold, window, segment)
``MAX_RATE``                 any rate or bandwidth (``*_rad_s``, ``*_deg_s``)
``MAX_SCALE``                any scale factor (``*_scale``: stiffness, masses, inertia)
``MAX_SEED``                 any seed (numpy ``SeedSequence`` entropy)
``MAX_COUNT``                populations, generations, particles, iterations
``MAX_EVALUATIONS``          GA population x generations, PSO particles x iterations
===========================  ==============================================
"""

from __future__ import annotations

import reprlib
from typing import Any

__all__ = [
    "MAX_FILE_BYTES", "MAX_YAML_DEPTH", "MAX_YAML_NODES", "MAX_INT_DIGITS", "MAX_STRING_CHARS",
    "MAX_LIST_ITEMS", "MAX_SAMPLES", "MAX_SIM_DURATION_S", "MAX_RUN_BYTES", "MAX_PD_UPDATES",
    "MAX_DURATION_S", "MAX_SCALE", "MAX_RATE", "short_number", "MAX_SEED", "MAX_COUNT", "MAX_EVALUATIONS", "RUN_BYTES_PER_SAMPLE_JOINT", "short", "clip", "run_bytes",
    "run_size_problem",
]

MAX_FILE_BYTES = 1_000_000
MAX_YAML_DEPTH = 40
MAX_YAML_NODES = 50_000
MAX_INT_DIGITS = 30
MAX_STRING_CHARS = 4_096
MAX_LIST_ITEMS = 1_000
MAX_SAMPLES = 500_000
MAX_SIM_DURATION_S = 3_600.0
MAX_RUN_BYTES = 2_000_000_000
MAX_PD_UPDATES = 50_000_000
MAX_DURATION_S = 3_600.0
MAX_SCALE = 1_000.0
MAX_RATE = 1.0e6
MAX_SEED = 2**63 - 1
MAX_COUNT = 100_000
MAX_EVALUATIONS = 2_000_000

RUN_BYTES_PER_SAMPLE_JOINT = 400
"""Estimated bytes a closed-loop run keeps per sample and joint: the recorded state, set
points, torques, target and terminal point (about 20 float64 per joint), the copies
made to write ``timeseries.csv`` and its text (measured on the paper run: about
250 bytes per sample and joint; rounded up)."""


class _Short(reprlib.Repr):
    def __init__(self) -> None:
        super().__init__()
        self.maxlevel = 3
        self.maxlist = self.maxtuple = self.maxdict = self.maxset = 8
        self.maxstring = 60
        self.maxother = 60

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 200:  # never build the decimal text of a huge integer
            return f"<integer of about {int(x.bit_length() * 0.30103) + 1} digits>"
        return super().repr_int(x, level)

    def repr_str(self, x: str, level: int) -> str:
        if len(x) > self.maxstring:  # slice before repr: a megabyte string is never copied whole
            return repr(x[: self.maxstring // 2]) + f"...<{len(x)} characters>"
        return repr(x)


_SHORT = _Short()


def short(value: Any, limit: int = 80) -> str:
    """A bounded ``repr`` of a user value: nesting, lists, strings and integers are truncated
    *before* formatting, so a huge value (an alias bomb, a megabyte string) costs nothing."""
    text = _SHORT.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def short_number(x: Any) -> str:
    """A number for a message, at most about 12 characters: ``1e+300``, ``3600``, ``0.0125``
    (an integer of many digits is written in the ``e`` notation, never digit by digit)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return short(x, 40)
    if isinstance(x, int):
        if abs(x) < 10**12:
            return str(x)
        return f"{float(x):.4g}" if x.bit_length() < 1000 else short(x)
    return f"{x:.6g}"


def clip(text: str, limit: int = 300) -> str:
    """``text`` cut to ``limit`` characters (with ``...``): for messages that embed user text."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def run_bytes(k_max: int, n_joints: int) -> int:
    """Estimated memory (bytes) of one closed-loop run of ``k_max`` samples."""
    return int(k_max) * int(n_joints) * RUN_BYTES_PER_SAMPLE_JOINT


def run_size_problem(k_max: int, dt_s: float, pd_substeps: int, n_joints: int) -> str | None:
    """Why a run of this size is refused, or None when it is within the bounds."""
    if k_max > MAX_SAMPLES:
        return (f"got {k_max} samples; expected at most {MAX_SAMPLES} (about "
                f"{run_bytes(k_max, n_joints) / 1e9:.3g} GB for this run; the bound is "
                f"{MAX_RUN_BYTES / 1e9:.3g} GB)")
    if k_max * dt_s > MAX_SIM_DURATION_S:
        return (f"got {k_max} samples of {dt_s} s = {k_max * dt_s:.6g} s simulated; expected at most "
                f"{MAX_SIM_DURATION_S:.0f} s")
    if run_bytes(k_max, n_joints) > MAX_RUN_BYTES:
        return (f"a run of {k_max} samples x {n_joints} joints needs about "
                f"{run_bytes(k_max, n_joints) / 1e9:.3g} GB; expected at most {MAX_RUN_BYTES / 1e9:.3g} GB")
    if k_max * pd_substeps > MAX_PD_UPDATES:
        return (f"got {k_max} samples x {pd_substeps} PD updates = {k_max * pd_substeps} updates; "
                f"expected at most {MAX_PD_UPDATES}")
    return None
