"""flexctl: planning and hierarchical MPC + PD control of a 6-DOF flexible-joint arm.

The public API (:mod:`flexctl.api`) is available here and loads its heavy modules on
first use, so ``import flexctl`` stays light::

    import flexctl
    cfg = flexctl.load_config("paper.yaml", overrides=["sim.k_max=100"])
    run = flexctl.simulate(cfg, strategy="pd")
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

__all__ = ["__version__", "load_config", "plan", "simulate", "compare", "strategy_names", "Comparison"]

_API = frozenset(__all__) - {"__version__"}


def __getattr__(name: str) -> Any:
    if name in _API:
        from flexctl import api  # lazy: numpy, scipy, pydantic load on first use

        return getattr(api, name)
    raise AttributeError(f"module 'flexctl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _API)
