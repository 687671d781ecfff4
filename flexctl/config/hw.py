"""Bench-hardware schema (``hw:`` section). Owned by the hardware work (issue 6)."""

from __future__ import annotations

from flexctl.config.base import StrictModel

__all__ = ["HwConfig"]


class HwConfig(StrictModel):
    """Placeholder until the bench hardware lands."""
