"""Loading the stored solve_ivp reference run of the paper PD run.

It ships inside the package (``flexctl/resources/reference/paper_pd_reference.npz``, package
data), so ``flexctl reproduce`` from an installed wheel computes the integrator-accuracy
section as a source checkout does; ``benchmarks/make_reference.py`` regenerates it.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["load_reference", "packaged_reference_path", "REFERENCE_FILE"]

REFERENCE_FILE = "paper_pd_reference.npz"
"""File name of the stored reference in ``flexctl/resources/reference/``."""


def packaged_reference_path() -> Path:
    """Path of the reference shipped in the package (a real file: flexctl is never run from a zip)."""
    return Path(str(resources.files("flexctl.resources") / "reference" / REFERENCE_FILE))


def load_reference(path: Path) -> dict | None:
    """The stored reference as plain values, or None when the file is absent."""
    path = Path(path)
    if not path.exists():
        return None
    with np.load(path) as z:
        return {"states": z["states"], "set_points": z["set_points"], "nfev": int(z["nfev"]),
                "wall_time_s": float(z["wall_time_s"]), "rtol": float(z["rtol"]), "atol": float(z["atol"]),
                "method": str(z["method"]), "fingerprint": str(z["fingerprint"])}
