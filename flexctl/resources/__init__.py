"""Files that ship inside the flexctl package: the example configs and robot models.

``flexctl/resources/configs/`` holds ``paper.yaml`` (the paper's simulation study),
``learm.yaml`` (the LeArm bench), ``panda.yaml`` and ``ur5.yaml`` (the same study on two
published arms), ``suite.yaml`` and ``suite-panda.yaml`` (the generalisation suites of the paper arm
and the Panda) and ``robots/`` (the robot models
they name, with the URDFs the Panda and UR5 models read and their licence notes);
``flexctl/resources/tuned/<suite>/`` holds the ``flexctl tune`` overlays the reproduction's
generalisation section uses.
A source checkout shows the same folder as ``configs/`` (a symbolic link, so there is
one copy). They are read through :mod:`importlib.resources`, so an installed wheel
finds them from any folder; ``flexctl init DIR`` copies them into a folder to edit.
"""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

__all__ = ["configs_dir", "robots_dir", "example_config", "EXAMPLE_CONFIGS", "SUITE_CONFIGS", "init_folder",
           "tuned_files"]

EXAMPLE_CONFIGS = ("paper.yaml", "learm.yaml", "panda.yaml", "ur5.yaml", "suite.yaml", "suite-panda.yaml")
"""The example configs ``flexctl init`` copies (with every robot file under ``robots/``)."""


def configs_dir() -> Path:
    """The packaged example-config folder (a real folder: flexctl is never run from a zip)."""
    root = resources.files("flexctl.resources") / "configs"
    return Path(str(root))


def robots_dir() -> Path:
    """The packaged robot models (``<name>.yaml``), searched last for a robot given by name."""
    return configs_dir() / "robots"


def example_config(name: str) -> Path:
    """Path of a packaged example config (``paper.yaml`` or ``learm.yaml``)."""
    if name not in EXAMPLE_CONFIGS:
        raise ValueError(f"unknown example config {name!r}; expected one of {EXAMPLE_CONFIGS}")
    return configs_dir() / name


SUITE_CONFIGS = ("suite.yaml", "suite-panda.yaml")
"""The suites of the reproduction's generalisation section (one per arm)."""


def tuned_files(suite_config: str) -> list[Path]:
    """The packaged ``tuned.yaml`` overlays of a suite config (``tuned/<stem>/<strategy>.yaml``), sorted."""
    folder = Path(str(resources.files("flexctl.resources"))) / "tuned" / Path(suite_config).stem
    return sorted(folder.glob("*.yaml")) if folder.is_dir() else []


def init_folder(target: Path) -> tuple[list[Path], list[Path]]:
    """Copy the example configs and robot files into ``target`` (created if absent).

    An existing file is never overwritten: it is reported as skipped.

    Returns
    -------
    written, skipped : list of Path
        The files copied and the files left as they were.
    """
    src = configs_dir()
    files = [src / n for n in EXAMPLE_CONFIGS] + sorted(
        f for pattern in ("*.yaml", "*.urdf", "*.txt") for f in (src / "robots").glob(pattern))
    written: list[Path] = []
    skipped: list[Path] = []
    for f in files:
        dest = target / f.relative_to(src)
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            with open(dest, "xb") as fh:  # exclusive create: never replaces a file
                fh.write(f.read_bytes())
        except FileExistsError:
            skipped.append(dest)
            continue
        shutil.copymode(f, dest)
        written.append(dest)
    return written, skipped
