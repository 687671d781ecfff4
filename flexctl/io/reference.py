"""Loading the stored solve_ivp reference run (``tests/data/paper_pd_reference.npz``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["load_reference"]


def load_reference(path: Path) -> dict | None:
    """The stored reference as plain values, or None when the file is absent."""
    path = Path(path)
    if not path.exists():
        return None
    with np.load(path) as z:
        return {"states": z["states"], "set_points": z["set_points"], "nfev": int(z["nfev"]),
                "wall_time_s": float(z["wall_time_s"]), "rtol": float(z["rtol"]), "atol": float(z["atol"]),
                "method": str(z["method"]), "fingerprint": str(z["fingerprint"])}
