"""The layering of docs/architecture.md, checked on the real import statements of every module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "flexctl"

# flexctl sub-packages each layer may import (besides itself and the shared leaf modules)
SHARED = {"errors", "paper", "resources", "__init__"}
ALLOWED = {
    "core": set(),
    "planning": {"core"},
    "control": {"core"},
    "sim": {"core", "control", "planning"},
    "experiments": {"sim", "control", "planning", "core", "config"},
    "hw": {"core", "control", "config", "io"},
    "config": {"core"},
    "io": {"core", "sim", "planning", "experiments", "config"},
    "cli": {"core", "planning", "control", "sim", "experiments", "hw", "config", "io"},
}
# single modules a layer may import beyond ALLOWED (light at import, checked below): the controller
# settings dataclasses the config sections are generated from; the one strategy registry, whose
# bench factories the bench builds its strategies with
EDGES = {"config": {"flexctl.control.settings", "flexctl.hw.settings"}, "hw": {"flexctl.experiments.strategies"}}
# third-party modules confined to one place
CONFINED = {
    "typer": lambda mod: mod.startswith("flexctl.cli"),
    "rich": lambda mod: mod.startswith("flexctl.cli"),
    "click": lambda mod: False,  # typer vendors click; never import it directly
    "serial": lambda mod: mod.startswith("flexctl.hw"),
    "clarabel": lambda mod: mod == "flexctl.core.qp",
    "matplotlib": lambda mod: mod.startswith("flexctl.io"),
    "numba": lambda mod: mod == "flexctl.core.kernels",
}
# experiments/core/planning/control/sim do no file I/O or printing
PURE_LAYERS = {"core", "planning", "control", "sim", "experiments"}


def _modules() -> list[tuple[str, Path]]:
    out = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        name = ".".join(rel.parts)
        if name.endswith(".__init__"):
            name = name[: -len(".__init__")]
        out.append((name, path))
    return out


def _imports(path: Path, modname: str) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against the package
                base = modname.split(".")[: -node.level] if not path.name == "__init__.py" else \
                    modname.split(".")[: len(modname.split(".")) - node.level + 1]
                found.append(".".join(base + ([node.module] if node.module else [])))
            elif node.module:
                found.append(node.module)
    return found


MODULES = _modules()


def test_modules_found() -> None:
    names = {m for m, _ in MODULES}
    for layer in ALLOWED:
        assert f"flexctl.{layer}" in names


@pytest.mark.parametrize("modname,path", MODULES, ids=[m for m, _ in MODULES])
def test_layering(modname: str, path: Path) -> None:
    parts = modname.split(".")
    layer = parts[1] if len(parts) > 1 else None
    bad = []
    for imp in _imports(path, modname):
        top = imp.split(".")[0]
        if top in CONFINED and not CONFINED[top](modname):
            bad.append(f"{imp} (third-party module confined elsewhere)")
        if top == "flexctl" and layer in ALLOWED:
            target = imp.split(".")[1] if "." in imp else "__init__"
            if target in SHARED or target == layer or imp in EDGES.get(layer, ()):
                continue
            if target not in ALLOWED[layer]:
                bad.append(f"{imp} ({layer} may import {sorted(ALLOWED[layer]) or 'nothing'} of flexctl)")
    assert not bad, f"{modname} has forbidden imports: {bad}"


@pytest.mark.parametrize("modname,path", [m for m in MODULES if len(m[0].split(".")) > 1
                                          and m[0].split(".")[1] in PURE_LAYERS],
                         ids=[m for m, _ in MODULES if len(m.split(".")) > 1 and m.split(".")[1] in PURE_LAYERS])
def test_pure_layers_do_no_io(modname: str, path: Path) -> None:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("print", "open"):
            bad.append(f"line {node.lineno}: {node.func.id}()")
    assert not bad, f"{modname} prints or opens files: {bad}"


@pytest.mark.parametrize("modname", sorted(set().union(*EDGES.values())))
def test_extra_edges_are_light(modname: str) -> None:
    """A module other layers may import beyond their own pulls in, when imported, only the
    standard library and the shared leaf modules (imports inside functions run when called)."""
    import sys

    path = PKG.parent / (modname.replace(".", "/") + ".py")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = [a.name for n in tree.body if isinstance(n, ast.Import) for a in n.names]
    found += [n.module for n in tree.body if isinstance(n, ast.ImportFrom) and n.module]
    ok = set(sys.stdlib_module_names) | {"__future__"} | {f"flexctl.{m}" for m in SHARED} | set().union(*EDGES.values())
    bad = [m for m in found if m not in ok and m.split(".")[0] not in ok]
    assert not bad, f"{modname} imports {bad} when imported"


# hw/ modules that read the validated `hw:` section (HwConfig) themselves: its translation into
# domain objects (setup) and the set-up around a run: a session end to end (session), the
# bring-up, whose results are config files (bringup), the emulated rig built from the
# `hw.emulator` section (emulator) and the servo-family study over configs (family_check).
# Every other hw/ module, the bench loop among them, receives domain objects (a Rig, a
# Calibration, a SensorChain, a ServoModel, the settings dataclasses of flexctl.hw.settings).
HW_READS_CONFIG = {"setup", "session", "bringup", "emulator", "family_check"}


HW_DOMAIN = [m for m in MODULES if m[0].startswith("flexctl.hw.") and m[0].split(".")[2] not in HW_READS_CONFIG]


def test_hw_config_readers_exist() -> None:
    names = {m.split(".")[2] for m, _ in MODULES if m.startswith("flexctl.hw.")}
    assert HW_READS_CONFIG <= names and "flexctl.hw.loop" in {m for m, _ in HW_DOMAIN}


@pytest.mark.parametrize("modname,path", HW_DOMAIN, ids=[m for m, _ in HW_DOMAIN])
def test_hw_modules_receive_domain_objects(modname: str, path: Path) -> None:
    bad = [imp for imp in _imports(path, modname) if imp.startswith("flexctl.config")]
    assert not bad, f"{modname} imports {bad}; take a settings dataclass (flexctl.hw.settings) instead"


def test_no_import_cycles_between_modules() -> None:
    """No two flexctl modules import each other (at module level or inside a function)."""
    names = {m for m, _ in MODULES}
    deps = {m: {i for i in _imports(p, m) if i in names and i != m} for m, p in MODULES}
    # `from flexctl.cli import hw_bringup` names a module through its package
    for m, p in MODULES:
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                deps[m] |= {f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in names}
    pairs = sorted({tuple(sorted((a, b))) for a in deps for b in deps[a] if a in deps.get(b, ())})
    assert not pairs, f"modules importing each other: {pairs}"


def test_checker_catches_a_forbidden_edge(tmp_path: Path) -> None:
    """The checker itself must fail on a forbidden import (so the layering test can fail)."""
    f = tmp_path / "bad.py"
    f.write_text("import typer\nfrom flexctl.cli import app\n")
    imps = _imports(f, "flexctl.core.bad")
    assert "typer" in imps and "flexctl.cli" in imps
    assert not CONFINED["typer"]("flexctl.core.bad")
    assert "cli" not in ALLOWED["core"]
