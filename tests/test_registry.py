"""One strategy registry for the simulation and the bench (docs/architecture.md, "A strategy").

A new configurable strategy is its class, its settings dataclass and one registration line;
registered with a simulation and a bench factory it runs in ``simulate``'s runner and in the
bench loop (on the emulator, in simulated time), with its own log columns, its own config
section (``control.strategies.<name>``, ``hw.strategies.<name>``) validated like every other,
and every name says where it runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexctl.config.schema import load_config
from flexctl.control.settings import Settings, setting
from flexctl.control.strategy import Command, StrategyBase
from flexctl.errors import ConfigError, InputError
from flexctl.experiments import strategies as registry
from flexctl.experiments.runs import run_strategy
from flexctl.experiments.scenario import build_scenario

ROOT = Path(__file__).resolve().parents[1]
DELTA_DEG = 0.8  # the test strategy's set-point offset on joint 1, as a config sets it
STOP_AFTER = 70  # bench periods after which it says it is finished


@dataclass(frozen=True)
class OffsetSettings(Settings):
    """The test strategy's own settings: each field defined once, with its bounds."""

    delta_deg: float = setting(0.25, "Set-point offset on joint 1 (deg)", ge=-5.0, le=5.0)
    stop_after: int | None = setting(None, "Periods after which the strategy says it is finished", gt=0)


class OffsetStrategy(StrategyBase):
    """Set point = target + a constant offset on joint 1; logs the offset; finishes after a while."""

    name = "offset-test"
    log_columns = ("offset_deg",)

    def __init__(self, settings: OffsetSettings) -> None:
        self.delta, self.stop_after, self.k = np.radians(settings.delta_deg), settings.stop_after, 0

    def reset(self, ctx) -> None:
        self.target = np.array(ctx.target_q, dtype=float)
        self.k = 0

    def command(self, obs) -> Command:
        self.k += 1
        u = self.target[obs.k].copy()
        u[0] += self.delta
        return Command(u)

    @property
    def finished(self) -> bool:
        return self.stop_after is not None and self.k >= self.stop_after

    def log_values(self) -> list[float]:
        return [float(np.degrees(self.delta))]


@pytest.fixture
def offset_registered():
    saved = dict(registry._REGISTRY)
    registry.register("offset-test", lambda sc, s: OffsetStrategy(s), "test: target + offset",
                      bench=lambda hw, s: OffsetStrategy(s), settings=OffsetSettings)
    yield
    registry._REGISTRY.clear()
    registry._REGISTRY.update(saved)


@pytest.mark.parametrize("sets,delta_deg", [([], 0.25), ([f"control.strategies.offset-test.delta_deg={DELTA_DEG}"],
                                                             DELTA_DEG)])
def test_one_registration_runs_in_the_simulation(offset_registered, sets, delta_deg) -> None:
    sc = build_scenario(load_config(ROOT / "configs" / "paper.yaml", ["sim.k_max=40", *sets]))
    res = run_strategy(sc, registry.make_strategy("offset-test", sc))
    pd = run_strategy(sc, registry.make_strategy("pd", sc))
    shift = np.zeros(sc.model.n)
    shift[0] = np.radians(delta_deg)  # the config's value (or the setting's default) reached the strategy
    np.testing.assert_allclose(res.set_points, pd.set_points + shift, rtol=0, atol=1e-15)
    assert not np.allclose(res.q[-1], pd.q[-1])  # the offset reached the plant


@pytest.mark.parametrize("section,message", [
    ({"offset-test": {"delta_deg": 9.0}}, "control.strategies.offset-test.delta_deg: got 9.0"),
    ({"offset-test": {"delta": 0.1}}, "control.strategies.offset-test.delta"),
    ({"ofset-test": {"delta_deg": 0.1}}, "control.strategies.ofset-test: not a strategy that runs in the simulation"),
    ({"pd": {"gain": 1.0}}, "control.strategies.pd: a strategy without settings of its own; expected one of "
                            "offset-test"),
])
def test_a_strategy_section_is_validated_by_flexctl_check(offset_registered, cli, tmp_path, section, message) -> None:
    cfg = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    cfg.setdefault("control", {})["strategies"] = section
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    r = cli("check", str(path))
    assert r.returncode == 2, r.stdout + r.stderr
    assert message in r.stderr and "bad.yaml" in r.stderr and "Traceback" not in r.stderr
    with pytest.raises(ConfigError, match=message.split(":")[0].replace(".", r"\.")):
        registry.make_strategy("pd", build_scenario(load_config(path, ["sim.k_max=5"])))


def test_one_registration_runs_on_the_bench(offset_registered) -> None:
    from flexctl.hw.setup import make_bench
    from flexctl.hw.emulator import SimulatedBench

    hw = load_config(ROOT / "configs" / "learm.yaml", [f"hw.strategies.offset-test.delta_deg={DELTA_DEG}",
                                                      f"hw.strategies.offset-test.stop_after={STOP_AFTER}"]).hw

    class Log:
        def __init__(self) -> None:
            self.rows: list[list] = []

        def write(self, values) -> None:
            self.rows.append(list(values))

    sim = SimulatedBench(hw, np.random.default_rng(0))
    bench = make_bench(hw, "offset-test", sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep)
    cols, log = bench.columns(), Log()
    bench.run(log)
    assert cols[-1] == "offset_deg"
    assert len(log.rows) == STOP_AFTER  # `finished` ended the run
    rows = np.array(log.rows, dtype=float)
    assert np.all(rows[:, -1] == pytest.approx(DELTA_DEG))
    set1, target1 = rows[:, cols.index("set1_deg")], rows[:, cols.index("target1_deg")]
    # the set point sent is the target plus the offset, on the servos' whole-microsecond grid
    half_pulse_deg = 0.5 * np.degrees(1.0 / np.atleast_1d(bench.calib.us_per_rad)[0])
    np.testing.assert_allclose(set1 - target1, DELTA_DEG, rtol=0, atol=half_pulse_deg + 1e-9)


def test_names_say_where_they_run() -> None:
    assert set(registry.strategy_names("bench")) == {"pd", "hierarchical"}
    assert "hierarchical-ff" in registry.strategy_names("sim")
    assert registry.strategy_spec("hierarchical").runs_on == ("sim", "bench")
    hw = load_config(ROOT / "configs" / "learm.yaml").hw
    with pytest.raises(InputError, match="'hierarchical-ff' does not run on the bench"):
        registry.make_bench_strategy("hierarchical-ff", hw, "--strategy")
    # one name, one algorithm: the bench's hierarchy is the MPC over the servo model
    from flexctl.hw.strategies import ServoHierarchicalStrategy

    assert isinstance(registry.make_bench_strategy("hierarchical", hw), ServoHierarchicalStrategy)


def test_a_bench_only_strategy_is_not_offered_to_the_simulation(offset_registered) -> None:
    registry.register("bench-only-test", None, "test", bench=lambda hw: OffsetStrategy(OffsetSettings(0.0)))
    assert "bench-only-test" in registry.strategy_names("bench")
    assert "bench-only-test" not in registry.strategy_names("sim")
    sc = build_scenario(load_config(ROOT / "configs" / "paper.yaml", ["sim.k_max=5"]))
    with pytest.raises(InputError, match="does not run in the simulation"):
        registry.make_strategy("bench-only-test", sc)
    with pytest.raises(ValueError, match="module:function"):
        registry.register("bad-path-test", None, "test", bench="no_colon")


@pytest.mark.parametrize("how", [["--strategy", "hierarchical-ff"], ["--set", "hw.strategy=hierarchical-ff"]])
def test_hw_run_refuses_a_simulation_only_strategy(tmp_path, how) -> None:
    from tests.conftest import invoke_cli

    out = tmp_path / "run"
    ports = [a for n in ("upper_arm", "forearm", "hand") for a in ("--sensor-port", f"{n}=/dev/null")]
    r = invoke_cli("hw", "run", str(ROOT / "configs" / "learm.yaml"), *how, "--dry-run", *ports, "-o", str(out))
    assert r.returncode == 2, r.stderr
    where = "--strategy" if how[0] == "--strategy" else "hw.strategy"
    assert f"{where}: unknown strategy 'hierarchical-ff' ('hierarchical-ff' does not run on the bench)" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_tune_starts_from_a_strategy_settings_default_or_its_config_value(offset_registered) -> None:
    from flexctl.experiments.tune import default_values

    t = registry.Tunable("control.strategies.offset-test.delta_deg", -2.0, 2.0)
    assert default_values(load_config(ROOT / "configs" / "paper.yaml"), [t]) == {t.key: 0.25}
    cfg = load_config(ROOT / "configs" / "paper.yaml", [f"{t.key}={DELTA_DEG}"])
    assert default_values(cfg, [t]) == {t.key: DELTA_DEG}


def test_a_bad_bench_strategy_section_stops_hw_run_and_check_before_anything_starts(tmp_path, cli) -> None:
    out = tmp_path / "run"
    ports = [a for n in ("upper_arm", "forearm", "hand") for a in ("--sensor-port", f"{n}=/dev/null")]
    bad = ["--set", "hw.strategies.pd.gain=1.0"]
    r = cli("hw", "run", str(ROOT / "configs" / "learm.yaml"), *bad, "--dry-run", *ports, "-o", str(out))
    assert r.returncode == 2, r.stderr
    assert "hw.strategies.pd: a strategy without settings of its own" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
    r = cli("check", str(ROOT / "configs" / "learm.yaml"), *bad)
    assert r.returncode == 2 and "hw.strategies.pd" in r.stderr, r.stdout + r.stderr
