"""Command-line overrides of config values: ``--set KEY=VALUE`` and sweep grid points.

A key is a dotted path into the config as written (``control.mpc.np``,
``sim.dt_s``, ``plan.waypoints_deg``); list items are addressed by index
(``plan.waypoints_deg.1``). The value is parsed as YAML (``0.01``, ``[1, 2]``,
``true``, ``hold``), so anything a config file can say, an override can say.
Overrides are applied to the raw mapping *before* validation, so an override is
validated exactly like the file and an error names the key (``--set sim.dt_s``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Sequence

import yaml

from flexctl.config.limits import short
from flexctl.config.loader import parse_yaml_text
from flexctl.errors import ConfigError

__all__ = ["Override", "parse_override", "parse_overrides", "apply_overrides", "MAX_OVERRIDE_CHARS"]

MAX_OVERRIDE_CHARS = 10_000
"""Upper bound on the length of one ``KEY=VALUE`` text (longer is refused before parsing)."""

_SOURCE = "--set"


@dataclass(frozen=True)
class Override:
    """One override: the dotted path split into parts and the parsed value."""

    path: tuple[str, ...]
    value: Any

    @property
    def key(self) -> str:
        """The dotted path as written (``control.mpc.np``)."""
        return ".".join(self.path)

    def to_text(self) -> str:
        """``KEY=VALUE`` with the value as one-line YAML (for manifests and sweep tables)."""
        return f"{self.key}={yaml.safe_dump(self.value, default_flow_style=True, width=10**9).strip().removesuffix('...').strip()}"


def _parse_value(text: str, key: str) -> Any:
    if not text.strip():
        return ""
    try:
        # the bounded loader of config files: no tags, no objects, bounded depth and aliases
        return parse_yaml_text(text, _SOURCE)
    except ConfigError as exc:
        problem = "; ".join(exc.problems)
        raise ConfigError(_SOURCE, [f"{key}: cannot parse the value {short(text)} as YAML ({problem})"]) from None


def parse_override(text: str) -> Override:
    """Parse one ``KEY=VALUE`` text.

    Raises
    ------
    ConfigError
        No ``=``, an empty key or key part, an over-long text or a value that is not YAML.
    """
    if len(text) > MAX_OVERRIDE_CHARS:
        raise ConfigError(_SOURCE, [f"{short(text, 40)}: longer than {MAX_OVERRIDE_CHARS} characters"])
    if "=" not in text:
        raise ConfigError(_SOURCE, [f"{short(text)}: expected KEY=VALUE with a dotted KEY, "
                                    "for example sim.dt_s=0.01"])
    key, _, raw = text.partition("=")
    key = key.strip()
    parts = tuple(p.strip() for p in key.split("."))
    if not key or any(not p for p in parts):
        raise ConfigError(_SOURCE, [f"{short(key)}: expected a dotted key such as control.mpc.np"])
    return Override(parts, _parse_value(raw, key))


def parse_overrides(texts: Sequence[str] | None) -> list[Override]:
    """Parse every ``KEY=VALUE`` text (see :func:`parse_override`)."""
    return [parse_override(t) for t in (texts or ())]


def _set(node: Any, path: tuple[str, ...], value: Any, key: str) -> None:
    for depth, part in enumerate(path):
        last = depth == len(path) - 1
        where = ".".join(path[:depth + 1])
        if isinstance(node, list):
            try:
                idx = int(part)
            except ValueError:
                raise ConfigError(_SOURCE, [f"{key}: {where[:-len(part) - 1] or part!r} is a list; "
                                            f"expected an index, got {part!r}"]) from None
            if not -len(node) <= idx < len(node):
                raise ConfigError(_SOURCE, [f"{key}: index {idx} out of range (the list has {len(node)} items)"])
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                child = node.get(part)
                if child is None:
                    child = node[part] = {}
                elif not isinstance(child, (dict, list)):
                    hint = ("; it names a robot file: edit that file (flexctl init copies the "
                            "robots), or override the whole mapping") if where == "robot" else ""
                    raise ConfigError(_SOURCE, [f"{key}: {where!r} holds a single value, "
                                                f"so it has no field {path[depth + 1]!r}{hint}"])
                node = child
        else:  # pragma: no cover - guarded by the branches above
            raise ConfigError(_SOURCE, [f"{key}: cannot descend into {where!r}"])


def apply_overrides(data: dict[str, Any], overrides: Sequence[Override | str]) -> dict[str, Any]:
    """Return a deep copy of the raw config mapping ``data`` with ``overrides`` applied in order.

    Unknown keys are not caught here: the result is validated like a file, and the
    validator names the field (``control.mpc.nq: unknown key``).
    """
    out = copy.deepcopy(data)
    for ov in overrides:
        if isinstance(ov, str):
            ov = parse_override(ov)
        _set(out, ov.path, copy.deepcopy(ov.value), ov.key)
    return out
