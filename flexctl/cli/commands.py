"""Import every command module so that it registers on :data:`flexctl.cli.app.app`."""

from flexctl.cli import basic, sim  # noqa: F401
from flexctl.cli import hw  # noqa: F401
