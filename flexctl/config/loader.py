"""YAML loading and validation with precise, user-facing error messages.

Every failure becomes a :class:`flexctl.errors.ConfigError` that names the file,
the field path, the offending value and what was expected; nothing here lets a
traceback reach the user.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from flexctl.errors import ConfigError

__all__ = ["read_yaml", "validate", "load_model", "format_validation_error", "robot_search_dirs",
           "resolve_named_file"]

M = TypeVar("M", bound=BaseModel)


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate mapping keys (PyYAML silently keeps the last)."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    mapping: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in mapping:
            mark = key_node.start_mark
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (line {mark.line + 1}, column {mark.column + 1})",
                mark)
        mapping[key] = loader.construct_object(value_node, deep=deep)
    return mapping


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML mapping from ``path``.

    Raises
    ------
    ConfigError
        Missing or unreadable file, YAML syntax error (with line and column),
        duplicate keys, or a top level that is not a mapping.
    """
    p = Path(path)
    name = str(path)
    if not p.exists():
        raise ConfigError(name, ["file not found"])
    if p.is_dir():
        raise ConfigError(name, ["is a directory, expected a YAML file"])
    try:
        text = p.read_text(encoding="utf-8")
    except PermissionError:
        raise ConfigError(name, ["permission denied: cannot read the file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(name, [f"cannot read the file: {exc}"]) from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = exc.problem or str(exc)
        raise ConfigError(name, [f"YAML syntax error at {where}{what}"]) from None
    except yaml.YAMLError as exc:
        raise ConfigError(name, [f"YAML error: {exc}"]) from None
    if data is None:
        raise ConfigError(name, ["file is empty, expected a YAML mapping"])
    if not isinstance(data, dict):
        raise ConfigError(name, [f"top level is a {type(data).__name__}, expected a YAML mapping"])
    return data


def _loc_to_path(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _short(value: Any, limit: int = 80) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def format_validation_error(exc: ValidationError, prefix: str = "") -> list[str]:
    """Turn a pydantic ValidationError into ``path: got VALUE; expected ...`` lines."""
    lines = []
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        path = _loc_to_path(loc)
        if prefix:
            path = f"{prefix}.{path}" if path != "(top level)" else prefix
        kind = err.get("type", "")
        msg = err.get("msg", "invalid value")
        if kind == "missing":
            lines.append(f"{path}: missing required field")
        elif kind == "extra_forbidden":
            lines.append(f"{path}: unknown key (got {_short(err.get('input'))}); check the spelling, "
                         "`flexctl schema` lists the allowed keys")
        else:
            msg = msg.removeprefix("Value error, ")
            lines.append(f"{path}: got {_short(err.get('input'))}; expected: {msg}")
    return lines


def validate(data: Any, model: type[M], file: str, prefix: str = "") -> M:
    """Validate ``data`` against ``model``; raise :class:`ConfigError` naming ``file``."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(file, format_validation_error(exc, prefix)) from None


def load_model(path: str | os.PathLike, model: type[M]) -> M:
    """Read and validate a YAML file as ``model``."""
    return validate(read_yaml(path), model, str(path))


def robot_search_dirs(config_dir: Path | None = None) -> list[Path]:
    """Folders searched for a robot given by name (``paper-arm`` -> ``paper-arm.yaml``).

    In order: ``<config dir>/robots``, ``<config dir>``, ``./configs/robots``, each
    folder of ``$FLEXCTL_ROBOT_PATH`` (os.pathsep-separated), and the
    ``configs/robots`` folder of the source checkout flexctl runs from.
    """
    dirs: list[Path] = []
    if config_dir is not None:
        dirs += [config_dir / "robots", config_dir]
    dirs.append(Path.cwd() / "configs" / "robots")
    env = os.environ.get("FLEXCTL_ROBOT_PATH")
    if env:
        dirs += [Path(d) for d in env.split(os.pathsep) if d]
    dirs.append(Path(__file__).resolve().parents[2] / "configs" / "robots")
    seen: list[Path] = []
    for d in dirs:
        if d not in seen:
            seen.append(d)
    return seen


def resolve_named_file(ref: str, search: list[Path], base: Path | None, file: str, field: str) -> Path:
    """Resolve ``ref`` as a path (relative to ``base``) or a name looked up in ``search``.

    Raises :class:`ConfigError` listing the places searched when nothing matches.
    """
    looks_like_path = ref.endswith((".yaml", ".yml")) or "/" in ref or os.sep in ref
    if looks_like_path:
        p = Path(ref)
        if not p.is_absolute() and base is not None:
            p = base / p
        if p.is_file():
            return p
        raise ConfigError(file, [f"{field}: got {ref!r}; expected an existing YAML file (looked at {p})"])
    for d in search:
        for suffix in (".yaml", ".yml"):
            p = d / f"{ref}{suffix}"
            if p.is_file():
                return p
    where = ", ".join(str(d) for d in search)
    raise ConfigError(file, [f"{field}: got {ref!r}; expected a known name (searched {where}) or a path"])
