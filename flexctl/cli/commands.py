"""The command table: which module defines each top-level command, and its one-line help.

Command modules are imported only when their command runs (or its own ``--help`` is
asked for), so ``flexctl --help`` and ``flexctl --version`` start without numpy, scipy
or pydantic. The one-line help shown by ``flexctl --help`` is kept here;
``tests/test_install.py`` checks it against each command's docstring. A new command
module adds its rows here (order = help order). The module field may list several
modules separated by commas (a group whose subcommands live in more than one module);
modules that are not installed are skipped, and a row whose first module is absent
is not shown.
"""

from __future__ import annotations

COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("init", "flexctl.cli.basic",
     "Copy the example configs (paper.yaml, learm.yaml, panda.yaml, ur5.yaml) and robot files into DIR, ready to edit and run."),
    ("plan", "flexctl.cli.planning",
     "Plan the time-optimal 3-5-3: writes plan.json and trajectory.csv (or the Table 5 study)."),
    ("simulate", "flexctl.cli.sim",
     "Simulate one strategy on the flexible-joint arm; write timeseries.csv and summary.json."),
    ("compare", "flexctl.cli.sim",
     "Strategies on the same scenario: SSE table against a baseline (paper Table 6) and a PD-gain sweep."),
    ("noise", "flexctl.cli.sim",
     "Case 1: uniform noise on every measured angle, every strategy over several seeds."),
    ("disturb", "flexctl.cli.sim",
     "Robustness cases: measurement offset (paper Case 2, default), physical torques, state steps, payload, sensing, delay."),
    ("hw", "flexctl.cli.hw,flexctl.cli.hw_bringup",
     "LeArm bench over serial with BWT901CL sensor feedback (docs/hardware.md)."),
    ("sweep", "flexctl.cli.sweep",
     "Sweep config values: every grid point x strategy (x seed) -> sweep.csv, sweep.json, figures."),
    ("robust", "flexctl.cli.robust",
     "Monte-Carlo over the simulated arm (robust: distributions of plant: parameters); every strategy sees the same draws."),
    ("suite", "flexctl.cli.suite",
     "Every strategy on generated held-out scenarios: ratios to the best, win rates, performance profiles."),
    ("tune", "flexctl.cli.suite",
     "Tune a strategy's declared settings on the suite's train split; write tuned.yaml and the history."),
    ("reproduce", "flexctl.cli.reproduce",
     "Reproduce the paper's tables and figures from the packaged configs and write REPORT.md beside them."),
    ("plot", "flexctl.cli.sim",
     "Draw the figures of a result folder (terminal trajectories, joint angles, sweep)."),
    ("clean", "flexctl.cli.clean",
     "Remove the staging folders (.NAME.*.partial) of killed flexctl runs under DIR; nothing else is touched."),
    ("bench", "flexctl.cli.bench",
     "Measure speed: planning, plant step, PD and hierarchical runs, MPC step times, whole processes."),
    ("robot", "flexctl.cli.robot",
     "Robot models: `flexctl robot show NAME|PATH` prints the chain, its units and where each value came from; `flexctl robot export NAME|PATH --urdf OUT` or `--mjcf OUT` writes it for other tools."),
    ("check", "flexctl.cli.basic",
     "Validate CONFIG with every check a run makes, and print the resolved config (robot inline, defaults filled)."),
    ("schema", "flexctl.cli.basic",
     "Print the JSON Schema of config files (for editor completion and checking)."),
    ("fk", "flexctl.cli.basic",
     "Forward kinematics: terminal point (mm) and orientation for joint angles (deg)."),
    ("ik", "flexctl.cli.basic",
     "Position inverse kinematics by damped least squares (joints not used are held)."),
)
