"""Import every command module so that it registers on :data:`flexctl.cli.app.app`."""

from flexctl.cli import planning, sim, hw, reproduce, bench, basic  # noqa: F401  (order = help order)
from flexctl.cli import sweep  # noqa: F401
from flexctl.cli import robust  # noqa: F401,E402
