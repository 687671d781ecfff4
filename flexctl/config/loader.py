"""YAML loading and validation with precise, user-facing error messages.

Every failure becomes a :class:`flexctl.errors.ConfigError` that names the file,
the field path, the offending value and what was expected; nothing here lets a
traceback reach the user.
"""

from __future__ import annotations

import copy
import functools
import math
import os
from pathlib import Path
from typing import Any, Callable, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from flexctl.config import limits
from flexctl.config.base import FIELD_MARK
from flexctl.errors import ConfigError

__all__ = ["read_bounded", "read_yaml", "parse_yaml_text", "validate", "load_model", "format_validation_error",
           "robot_search_dirs", "resolve_named_file", "is_config_mapping"]

M = TypeVar("M", bound=BaseModel)


class _LimitError(yaml.YAMLError):
    """A YAML document exceeds one of the bounds of :mod:`flexctl.config.limits`."""

    def __init__(self, message: str, mark: Any = None) -> None:
        super().__init__(message)
        self.message = message
        self.mark = mark

    def where(self) -> str:
        m = self.mark
        return f"line {m.line + 1}, column {m.column + 1}: " if m is not None else ""


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate mapping keys (PyYAML silently keeps the last) and
    bounds nesting depth, alias expansion, integer digits and string lengths
    (:mod:`flexctl.config.limits`), so no document can hang or exhaust the loader."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > limits.MAX_YAML_DEPTH:
                raise _LimitError(f"nested deeper than {limits.MAX_YAML_DEPTH} levels",
                                  self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self) -> Any:
        node = super().compose_document()
        _check_expanded(node)
        return node


def _check_expanded(root: yaml.Node) -> None:
    """Bound the document as it expands (aliases repeat their anchor): depth and value count.

    Heights and sizes are memoised per node, so an alias bomb costs linear time to detect.
    """
    height: dict[int, int] = {}
    size: dict[int, int] = {}
    active: set[int] = set()

    def visit(node: yaml.Node, depth: int) -> None:
        key = id(node)
        if key in height:
            if depth + height[key] > limits.MAX_YAML_DEPTH:
                raise _LimitError(f"nested deeper than {limits.MAX_YAML_DEPTH} levels once aliases "
                                  "are expanded", node.start_mark)
            return
        if key in active:
            raise _LimitError("an alias refers to a value that contains it (recursive alias)",
                              node.start_mark)
        if depth > limits.MAX_YAML_DEPTH:
            raise _LimitError(f"nested deeper than {limits.MAX_YAML_DEPTH} levels once aliases are "
                              "expanded", node.start_mark)
        children: list[yaml.Node] = []
        if isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        active.add(key)
        for c in children:
            visit(c, depth + 1)
        active.discard(key)
        height[key] = 1 + max((height[id(c)] for c in children), default=0)
        size[key] = 1 + sum(size[id(c)] for c in children)
        if size[key] > limits.MAX_YAML_NODES:
            raise _LimitError(f"more than {limits.MAX_YAML_NODES} values once aliases are expanded "
                              "(an alias bomb?)", node.start_mark)

    visit(root, 1)


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    loader.flatten_mapping(node)
    mapping: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in mapping
        except TypeError:  # an unhashable key (a list or mapping used as a key)
            raise yaml.constructor.ConstructorError(
                None, None, f"a key must be a plain value, got {limits.short(key)}",
                key_node.start_mark) from None
        if duplicate:
            mark = key_node.start_mark
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {limits.short(key)} (line {mark.line + 1}, column {mark.column + 1})",
                mark)
        mapping[key] = loader.construct_object(value_node, deep=deep)
    return mapping


def _construct_int(loader: _UniqueKeyLoader, node: yaml.ScalarNode) -> int:
    digits = sum(ch.isalnum() for ch in str(node.value))
    if digits > limits.MAX_INT_DIGITS:
        raise _LimitError(f"an integer of {digits} digits; expected at most {limits.MAX_INT_DIGITS}",
                          node.start_mark)
    return yaml.SafeLoader.construct_yaml_int(loader, node)


def _construct_str(loader: _UniqueKeyLoader, node: yaml.ScalarNode) -> str:
    if len(node.value) > limits.MAX_STRING_CHARS:
        raise _LimitError(f"a text of {len(node.value)} characters; expected at most "
                          f"{limits.MAX_STRING_CHARS}", node.start_mark)
    return yaml.SafeLoader.construct_yaml_str(loader, node)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_UniqueKeyLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_UniqueKeyLoader.add_constructor("tag:yaml.org,2002:str", _construct_str)


_CACHED_TEXT_CHARS = 1 << 16


def _parse(text: str) -> Any:
    return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - SafeLoader subclass


@functools.lru_cache(maxsize=256)  # at most 256 x 64 K characters; a document that fails is not kept
def _parse_cached(text: str) -> Any:
    return _parse(text)


def parse_yaml_text(text: str, name: str) -> Any:
    """Parse YAML ``text`` with the bounded loader; errors become :class:`ConfigError` naming ``name``.

    Returns whatever the document holds (None for an empty document), a fresh object on every
    call (documents up to :data:`_CACHED_TEXT_CHARS` characters are parsed once per process and
    copied: a suite or tune task re-reads the same robot file and ``--set`` values per run).
    """
    try:
        if len(text) <= _CACHED_TEXT_CHARS:
            return copy.deepcopy(_parse_cached(text))
        return _parse(text)
    except _LimitError as exc:
        raise ConfigError(name, [f"YAML refused at {exc.where()}{exc.message} "
                                 "(the bounds are listed in docs/conventions.md)"]) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        what = exc.problem or str(exc)
        raise ConfigError(name, [f"YAML syntax error at {where}{limits.clip(str(what), 200)}"]) from None
    except yaml.YAMLError as exc:
        raise ConfigError(name, [f"YAML error: {limits.clip(str(exc), 200)}"]) from None
    except RecursionError:  # a bound above should have caught it first
        raise ConfigError(name, [f"YAML nested too deeply (at most {limits.MAX_YAML_DEPTH} levels)"]) from None


_CHUNK = 1 << 16


def read_bounded(path: str | os.PathLike, limit: int, error: Callable[[str], Exception], *,
                 what: str = "a file", hint: str = "") -> bytes:
    """The bytes of ``path``, reading at most ``limit + 1`` bytes whatever the file claims to be.

    The bound is on the bytes read, not on the size a file reports: a pipe, a FIFO or a
    device (``/dev/zero``) is read in chunks and refused as soon as it passes ``limit``, so
    memory stays bounded. ``error(problem)`` builds the exception raised (a
    :class:`flexctl.errors.FlexctlError` subclass of the caller's choice, exit code 2).

    Raises
    ------
    Exception
        ``error(problem)``: missing, a folder, unreadable, or more than ``limit`` bytes.
    """
    p = Path(path)
    try:
        if p.is_dir():
            return _raise(error, f"is a directory, expected {what}")
        chunks: list[bytes] = []
        n = 0
        with p.open("rb", buffering=0) as fh:
            while n <= limit:
                chunk = fh.read(min(_CHUNK, limit + 1 - n))
                if not chunk:
                    break
                chunks.append(chunk)
                n += len(chunk)
    except FileNotFoundError:
        return _raise(error, "file not found")
    except PermissionError:
        return _raise(error, "permission denied: cannot read the file")
    except OSError as exc:
        return _raise(error, f"cannot read the file: {limits.clip(exc.strerror or str(exc), 200)}")
    if n > limit:
        kind = "" if p.is_file() else " (a stream or device, read up to the limit)"
        return _raise(error, f"more than {limit} bytes{kind}; expected {what} of at most {limit} bytes"
                             + (f" ({hint})" if hint else ""))
    return b"".join(chunks)


def _raise(error: Callable[[str], Exception], problem: str) -> Any:
    raise error(problem)


def read_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML mapping from ``path``.

    Raises
    ------
    ConfigError
        Missing or unreadable file, a file over ``limits.MAX_FILE_BYTES``, YAML syntax error
        (with line and column), duplicate keys, a document over the bounds of
        :mod:`flexctl.config.limits`, or a top level that is not a mapping.
    """
    name = str(path)
    raw = read_bounded(path, limits.MAX_FILE_BYTES, lambda problem: ConfigError(name, [problem]),
                       what="a YAML file", hint="not a flexctl config?")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(name, [f"cannot read the file: {limits.clip(str(exc), 200)}"]) from None
    data = parse_yaml_text(text, name)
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
    return limits.short(value, limit)


def format_validation_error(exc: ValidationError, prefix: str = "") -> list[str]:
    """Turn a pydantic ValidationError into ``path: got VALUE; expected ...`` lines."""
    lines = []
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        path = limits.clip(_loc_to_path(loc), 200)
        if prefix:
            path = f"{prefix}.{path}" if path != "(top level)" else prefix
        kind = err.get("type", "")
        msg = err.get("msg", "invalid value")
        if kind == "missing":
            lines.append(f"{path}: missing required field")
        elif kind == "extra_forbidden":
            lines.append(f"{path}: unknown key (got {_short(err.get('input'))}); check the spelling, "
                         "`flexctl schema` lists the allowed keys")
        elif kind == "value_error" and isinstance(err.get("input"), dict):
            # a check across a section's fields: its message names the fields and values
            msg = limits.clip(msg.removeprefix("Value error, "), 400)
            if msg.startswith(FIELD_MARK):  # about one field of the section: name it in the path
                field, _, msg = msg.removeprefix(FIELD_MARK).partition(": ")
                path = field if path == "(top level)" else f"{path}.{field}"
            lines.append(msg if path == "(top level)" else f"{path}: {msg}")
        else:
            msg = limits.clip(msg.removeprefix("Value error, "), 400)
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

    In order: ``<config dir>/robots`` (the layout ``flexctl init`` writes), each folder of
    ``$FLEXCTL_ROBOT_PATH`` (``os.pathsep``-separated), then the robot models packaged
    with flexctl. The config's own folder is not searched, so a config is never taken
    for a robot file.
    """
    from flexctl.resources import robots_dir  # importlib.resources only when needed

    dirs: list[Path] = []
    if config_dir is not None:
        dirs.append(Path(config_dir) / "robots")
    env = os.environ.get("FLEXCTL_ROBOT_PATH")
    if env:
        dirs += [Path(d) for d in env.split(os.pathsep) if d]
    dirs.append(robots_dir())
    seen: list[Path] = []
    for d in dirs:
        if d not in seen:
            seen.append(d)
    return seen


ROOT_CONFIG_KEYS = ("robot", "plan", "control", "sim", "cases", "sweep", "hw")


def is_config_mapping(data: dict) -> bool:
    """True when a YAML mapping is a root config (has ``robot:`` or a run section), not a robot model."""
    return "joints" not in data and any(k in data for k in ROOT_CONFIG_KEYS)


def resolve_named_file(ref: str, search: list[Path], base: Path | None, file: str, field: str) -> Path:
    """Resolve ``ref`` as a path (relative to ``base``) or a name looked up in ``search``.

    Raises :class:`ConfigError` listing the places searched when nothing matches.
    """
    shown = limits.short(ref)
    looks_like_path = ref.endswith((".yaml", ".yml")) or "/" in ref or os.sep in ref
    if looks_like_path:
        p = Path(ref)
        if not p.is_absolute() and base is not None:
            p = base / p
        if p.is_file():
            return p
        raise ConfigError(file, [f"{field}: got {shown}; expected an existing YAML file (looked at {p})"])
    for d in search:
        for suffix in (".yaml", ".yml"):
            p = d / f"{ref}{suffix}"
            if p.is_file():
                return p
    where = ", ".join(str(d) for d in search)
    raise ConfigError(file, [f"{field}: got {shown}; expected a known name (searched {where}) or a path"])
