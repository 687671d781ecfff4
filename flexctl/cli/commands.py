"""Import every command module so that it registers on :data:`flexctl.cli.app.app`."""

from flexctl.cli import basic, bench, hw, reproduce, sim  # noqa: F401
