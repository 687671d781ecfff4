"""Generated suites: reproducible disjoint splits, exact-optimum trajectories, ratios and profiles
recomputed from the table, tune on train only, and bad suite values rejected."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PAPER_CFG, invoke_cli

# short scenarios: small motions, a short hold (each run about 1-3 s simulated)
SHORT = ["--set", "suite.trajectory.limit_fraction=0.05", "--set", "suite.trajectory.hold_s=0.3",
         "--set", "suite.trajectory.v_max_rad_s={uniform: [1.5, 2.0]}", "--set", "suite.trajectory.min_travel_deg=2"]


def _cfg(*sets: str):
    from flexctl.config.schema import load_config

    return load_config(PAPER_CFG, list(sets))


def test_scenarios_are_reproducible_and_the_splits_disjoint() -> None:
    from flexctl.experiments.suite import draw_scenario

    cfg = _cfg()
    train = [draw_scenario(cfg, "train", i) for i in range(8)]
    test = [draw_scenario(cfg, "test", i) for i in range(8)]
    again = [draw_scenario(cfg, "test", i) for i in reversed(range(8))][::-1]
    assert [s.overrides for s in test] == [s.overrides for s in again]
    assert not {s.overrides for s in train} & {s.overrides for s in test}
    assert len({s.overrides for s in train + test}) == 16
    # another seed gives other scenarios; the draws do not depend on how many are asked for
    other = _cfg("suite.seed=1")
    assert draw_scenario(other, "test", 3).overrides != test[3].overrides


def test_changing_a_probability_moves_no_other_draw() -> None:
    from flexctl.experiments.suite import draw_scenario

    a = draw_scenario(_cfg("suite.sensing.noise_probability=0.0"), "test", 5)
    b = draw_scenario(_cfg("suite.sensing.noise_probability=1.0"), "test", 5)
    assert "noise" in b.cases and "noise" not in a.cases
    same = [k for k in a.params if k not in ("noise_amplitude_rad",)]
    assert [a.params[k] for k in same] == [b.params[k] for k in same]


def _peak_speed(w_rad: np.ndarray, times: np.ndarray) -> float:
    from flexctl.core.poly353 import Trajectory353

    tr = Trajectory353(w_rad, np.asarray(times, dtype=float))
    t = np.linspace(0.0, tr.duration_s, 4001)
    return float(np.max(np.abs(tr.evaluate(t)[1])))


def test_drawn_trajectories_are_within_limits_and_time_optimal() -> None:
    """Within the limit fraction; the speed limit reached (not exceeded) at the exact times; and no
    random split of the time among the segments, scaled to just feasible, is shorter."""
    from flexctl.config.schema import config_from_mapping, config_mapping
    from flexctl.experiments.suite import draw_scenario

    cfg = _cfg()
    frac = cfg.suite.trajectory.limit_fraction
    rng = np.random.default_rng(7)
    for i in range(2):
        sc = draw_scenario(cfg, "train", i)
        full = config_from_mapping(config_mapping(PAPER_CFG), list(sc.overrides), source_file=str(PAPER_CFG))
        w = np.asarray(full.plan.waypoints_deg)
        assert np.all(np.abs(w) <= 180.0 * frac + 1e-9)
        times = np.asarray(full.sim.target.times_s)
        v_max = full.plan.v_max_rad_s
        peak = _peak_speed(np.radians(w), times)
        assert peak <= v_max * (1 + 1e-6) and peak >= v_max * (1 - 1e-3)
        total = times.sum()
        for r in rng.dirichlet(np.ones(3), size=40):  # velocity scales as 1/s: s_min = peak(r) / v_max
            s = _peak_speed(np.radians(w), r) / v_max
            assert s >= total * (1 - 1e-4)
        assert full.sim.k_max == math.ceil((total + cfg.suite.trajectory.hold_s) / full.sim.dt_s - 1e-9)


def _suite(tmp: Path, *extra: str, name: str = "s") -> Path:
    out = tmp / name
    res = invoke_cli("suite", str(PAPER_CFG), "-n", "3", "--strategies", "pd,feedforward,feedforward-i",
                  *SHORT, "--out", str(out), "-q", *extra)
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.slow
def test_suite_json_is_recomputed_from_scenarios_csv(tmp_path: Path) -> None:
    out = _suite(tmp_path, "--workers", "1")
    rows = list(csv.DictReader(open(out / "scenarios.csv", encoding="utf-8")))
    summ = json.loads((out / "suite.json").read_text())["summary"]
    eps = summ["eps_mm2"]
    labels = ["pd", "feedforward", "feedforward-i"]
    cost = {}
    for r in rows:
        cost.setdefault(r["scenario"], {})[r["strategy"]] = (float(r["terminal_sse_mm2"]) if r["status"] == "ok"
                                                           else math.inf)
    assert len(cost) == 3 and all(len(c) == 3 for c in cost.values())
    for s in labels:
        ratios = sorted((cost[p][s] + eps) / (min(cost[p].values()) + eps) for p in cost)
        e = summ["strategies"][s]
        assert e["ratio"]["median"] == pytest.approx(ratios[1], rel=1e-12)
        assert e["ratio"]["worst"] == pytest.approx(ratios[-1], rel=1e-12)
        assert e["win_rate"] == pytest.approx(sum(x <= 1.0 + 1e-9 for x in ratios) / 3)
        for tau, rho in zip(summ["taus"], e["profile"]):
            assert rho == pytest.approx(sum(x <= tau for x in ratios) / 3)
    assert (out / "figures" / "suite_profiles.png").stat().st_size > 1000
    man = json.loads((out / "manifest.json").read_text())
    assert man["status"] == "complete" and "scenarios.csv" in man["files"]


@pytest.mark.slow
def test_same_files_for_one_and_two_workers_and_resume(tmp_path: Path) -> None:
    one = _suite(tmp_path, "--workers", "1", name="one")
    two = _suite(tmp_path, "--workers", "2", name="two")

    def table(p: Path) -> list[tuple]:
        rows = list(csv.DictReader(open(p / "scenarios.csv", encoding="utf-8")))
        return sorted(tuple(v for k, v in r.items() if k != "wall_s") for r in rows)

    assert table(one) == table(two)
    s1, s2 = (json.loads((p / "suite.json").read_text()) for p in (one, two))
    assert s1["summary"] == s2["summary"]
    # a table cut to its first rows is completed by --resume, to the same summary
    lines = (one / "scenarios.csv").read_text().splitlines(keepends=True)
    (two / "scenarios.csv").write_text("".join(lines[:4]))
    res = invoke_cli("suite", str(PAPER_CFG), "-n", "3", "--strategies", "pd,feedforward,feedforward-i", *SHORT,
                     "--out", str(two), "-q", "--resume")
    assert res.returncode == 0, res.stderr
    assert json.loads((two / "manifest.json").read_text())["resumed"] is True
    assert table(two) == table(one)


@pytest.mark.slow
def test_dask_gives_the_same_table(tmp_path: Path) -> None:
    local = _suite(tmp_path, "--workers", "2", name="local")
    dask = _suite(tmp_path, "--executor", "dask", "--workers", "2", name="dask")

    def table(p: Path) -> list[tuple]:
        rows = list(csv.DictReader(open(p / "scenarios.csv", encoding="utf-8")))
        return sorted(tuple(v for k, v in r.items() if k != "wall_s") for r in rows)

    assert table(local) == table(dask)


@pytest.mark.parametrize("args, needle", [
    (["--set", "suite.trajectory.limit_fraction=2"], "limit_fraction"),
    (["--set", "suite.sensing.delay_s={uniform: [0, 5]}"], "delay_s"),
    (["--set", "suite.plant.stiffness_scale={uniform: [0, 2]}"], "stiffness_scale"),
    (["--split", "validation"], "--split"),
    (["--strategies", "nope"], "nope"),
])
def test_bad_suite_values_exit_2(args: list[str], needle: str) -> None:
    res = invoke_cli("suite", str(PAPER_CFG), "-n", "1", *args, "-q")
    assert res.returncode == 2, res.stderr
    assert needle in res.stderr and "Traceback" not in res.stderr


def test_the_best_trial_fails_the_fewest_train_runs_then_settles_then_has_the_lowest_objective() -> None:
    from flexctl.experiments.tune import TuneResult

    def trial(i: int, obj: float, not_ok: int, pruned: bool = False, unsettled: int = 0) -> dict:
        return {"trial": i, "values": {"control.pd.zeta": 1.0 + i}, "objective": obj, "scenarios": 20,
                "pruned": pruned, "not_ok": not_ok, "unsettled": unsettled}

    res = TuneResult("pd", [], 20, 4, 0)
    # trial 1 has the lowest objective but one diverged run; trial 3 is lower still but pruned
    res.trials = [trial(0, 30.0, 0), trial(1, 12.0, 1), trial(2, 25.0, 0), trial(3, 5.0, 0, pruned=True)]
    assert res.best["trial"] == 2
    assert res.overlay() == {"control.pd.zeta": 3.0}
    res.trials[2]["unsettled"] = 1  # an exact run left off the target: the settled trial 0 wins
    assert res.best["trial"] == 0
    res.trials[2]["unsettled"] = 0
    res.trials[2]["not_ok"] = 2  # now every finished trial fails a run: the fewest failures win
    assert res.best["trial"] == 0


def test_unsettled_counts_exact_runs_that_end_the_hold_off_the_target() -> None:
    """Only ``ok`` runs on scenarios whose tags hold no noise, encoder, delay or payload count, at
    ``final_error_mm >= settle_mm``; nothing counts without a requirement."""
    from flexctl.experiments.suite import SuiteScenario
    from flexctl.experiments.tune import unsettled

    tags = [("clean",), ("state_step",), ("external_torque",), ("noise",), ("payload",), ("encoder", "state_step"),
            ("clean",)]
    scenarios = [SuiteScenario("train", i, f"train-{i:04d}", (), (), {}, t) for i, t in enumerate(tags)]
    assert [s.exact for s in scenarios] == [True, True, True, False, False, False, True]
    rows = [{"scenario": f"train-{i:04d}", "status": "ok", "final_error_mm": e}
            for i, e in enumerate((0.02, 0.01, 0.009, 5.0, 5.0, 5.0))]
    rows.append({"scenario": "train-0006", "status": "diverged", "final_error_mm": ""})  # counted elsewhere
    assert unsettled(rows, scenarios, 0.01) == 2
    assert unsettled(rows, scenarios, 0.03) == 0
    assert unsettled(rows, scenarios, None) == 0


def test_the_pd_update_check_is_the_bandwidth_rule_on_the_lightest_rotor_of_the_box() -> None:
    """The worst Kd h / J of a trial, recomputed from the rule Kd = 2 zeta w (J + H_ii(q0)) at every
    train start pose with the rotor inertia at the box's lower bound (0.7x on the Panda suite)."""
    from flexctl.config.schema import config_from_mapping, config_mapping
    from flexctl.core.plant import FlexibleJointPlant
    from flexctl.experiments.suite import suite_scenarios
    from flexctl.experiments.tune import pd_update_check
    from tests.conftest import CONFIGS

    src = CONFIGS / "suite-panda.yaml"
    data = config_mapping(src)
    base = config_from_mapping(dict(data), [])
    train = suite_scenarios(base, "train", 4)
    check = pd_update_check(data, [], train, str(src))
    plant = FlexibleJointPlant(base.robot.to_model())
    h = base.sim.dt_s / base.sim.pd_substeps
    lo = base.suite.plant.motor_inertia_scale.uniform[0]
    for w, zeta in ((30.0, 1.0), (76.5, 1.7)):
        want = 0.0
        for sc in train:
            q0 = np.radians(config_from_mapping(dict(data), list(sc.overrides)).plan.waypoints_deg[0])
            jeff = plant.J + np.diag(plant.dyn.mass_matrix(q0))
            want = max(want, float(np.max(2.0 * zeta * w * jeff * h / (lo * plant.J))))
        got = check({"control.pd.w_rad_s": w, "control.pd.zeta": zeta})
        assert got == pytest.approx(want, rel=1e-12)
    assert check({"control.pd.w_rad_s": 30.0, "control.pd.zeta": 1.0}) < 1.0  # the defaults are far from it


def test_the_pd_update_limit_is_the_differenced_one_where_the_box_draws_encoders() -> None:
    """30 PD updates per sample: 2 exp(-2/30) with encoders in the box, 1 + exp(-1/30) without."""
    from flexctl.config.schema import config_from_mapping, config_mapping
    from flexctl.experiments.tune import pd_update_limit
    from tests.conftest import CONFIGS

    data = config_mapping(CONFIGS / "suite-panda.yaml")
    assert pd_update_limit(config_from_mapping(dict(data), [])) == pytest.approx(2.0 * np.exp(-2.0 / 30), rel=1e-12)
    exact = config_from_mapping(dict(data), ["suite.sensing.encoder_probability=0"])
    assert pd_update_limit(exact) == pytest.approx(1.0 + np.exp(-1.0 / 30), rel=1e-12)


@pytest.mark.slow
def test_tune_does_not_run_a_trial_whose_pd_update_is_unstable(monkeypatch) -> None:
    """With the limit lowered below the faster trials' ratios, those trials make no run, count
    every train run as failed at the divergence cost, and the best is one that ran."""
    from flexctl.config.schema import config_mapping
    from flexctl.experiments import suite as suite_mod
    from flexctl.experiments import tune as tune_mod
    from flexctl.experiments.executor import ExecutorSpec

    ran: list[str] = []
    real = suite_mod.run_suite_task

    def spy(task):
        ran.append(task.strategy.label)
        return real(task)

    monkeypatch.setattr(tune_mod, "run_suite_task", spy)
    monkeypatch.setattr(tune_mod, "pd_update_limit", lambda cfg: 0.3)
    sets = [SHORT[i + 1] for i in range(0, len(SHORT), 2)]
    res = tune_mod.tune(config_mapping(PAPER_CFG), "pd", sets, budget=6, scenarios=2, seed=0, batch=3,
                        executor=ExecutorSpec("local", 1), source_file=str(PAPER_CFG), prune=False)
    unstable = [t for t in res.trials if t["pd_update_ratio"] >= 0.3]
    stable = [t for t in res.trials if t["pd_update_ratio"] < 0.3]
    assert unstable and stable, [t["pd_update_ratio"] for t in res.trials]
    for t in unstable:
        assert f"pd#{t['trial']}" not in ran
        assert t["not_ok"] == 2 and t["objective"] == pytest.approx(1e6 + 1e-4) and not t["pruned"]
    assert all(ran.count(f"pd#{t['trial']}") == 2 for t in stable)
    assert res.best["pd_update_ratio"] < 0.3


@pytest.mark.slow
def test_tune_counts_unsettled_exact_runs(monkeypatch) -> None:
    """With a settle requirement (here on ``pd``, 1 nm: nothing settles that close) every finished
    trial's unsettled runs are its ``ok`` runs on the exact train scenarios."""
    import dataclasses

    from flexctl.config.schema import config_mapping
    from flexctl.experiments import tune as tune_mod
    from flexctl.experiments.executor import ExecutorSpec
    from flexctl.experiments.suite import suite_scenarios

    spec = dataclasses.replace(tune_mod.strategy_spec("pd"), settle_mm=1e-6)
    monkeypatch.setattr(tune_mod, "strategy_spec", lambda name: spec)
    sets = [SHORT[i + 1] for i in range(0, len(SHORT), 2)]
    res = tune_mod.tune(config_mapping(PAPER_CFG), "pd", sets, budget=3, scenarios=6, seed=0, batch=3,
                        executor=ExecutorSpec("local", 1), source_file=str(PAPER_CFG), prune=False)
    train = suite_scenarios(_cfg(*sets), "train", 6)
    exact = sum(sc.exact for sc in train)
    assert 0 < exact < 6, [sc.tags for sc in train]
    for t in res.trials:
        assert t["not_ok"] == 0 and t["unsettled"] == exact
    assert res.to_dict()["settle_mm"] == 1e-6


def test_tuned_overlay_must_set_control_values(tmp_path: Path) -> None:
    bad = tmp_path / "tuned.yaml"
    bad.write_text("strategy: pd\noverrides: {plant.stiffness_scale: 2.0}\n")
    res = invoke_cli("suite", str(PAPER_CFG), "-n", "1", "--tuned", str(bad), "-q")
    assert res.returncode == 2 and "control.*" in res.stderr


@pytest.mark.slow
def test_tune_improves_on_the_defaults_and_reads_only_train(monkeypatch) -> None:
    from flexctl.config.schema import config_mapping
    from flexctl.experiments import suite as suite_mod
    from flexctl.experiments import tune as tune_mod
    from flexctl.experiments.executor import ExecutorSpec

    seen: list[str] = []
    real = suite_mod.draw_scenario

    def spy(cfg, split, index):
        seen.append(split)
        return real(cfg, split, index)

    monkeypatch.setattr(suite_mod, "draw_scenario", spy)
    sets = [SHORT[i + 1] for i in range(0, len(SHORT), 2)] + ["control.mpc.np=20"]
    res = tune_mod.tune(config_mapping(PAPER_CFG), "pd", sets, budget=6, scenarios=2, seed=0, batch=3,
                        executor=ExecutorSpec("local", 1), source_file=str(PAPER_CFG))
    assert set(seen) == {"train"}
    assert res.default["values"] == {"control.pd.w_rad_s": 30.0, "control.pd.zeta": 1.0}
    # the overlay reproduces what was tuned: the control values set for the search, not the suite's
    assert res.overlay() == {"control.mpc.np": 20, **res.best["values"]}
    assert res.best["objective"] < res.default["objective"]
    assert len(res.trials) == 6
    lo, hi = 10.0, 80.0
    assert all(lo <= t["values"]["control.pd.w_rad_s"] <= hi for t in res.trials)


@pytest.mark.slow
def test_tune_command_writes_an_overlay_that_suite_runs(tmp_path: Path) -> None:
    """`flexctl tune` end to end: tuned.yaml names the strategy, its searched values and the control
    value set for the search (not the suite's), tune.json says it; `suite --tuned` runs it."""
    import yaml

    out = tmp_path / "tune"
    res = invoke_cli("tune", str(PAPER_CFG), "--strategy", "pd", "--budget", "2", "--scenarios", "1", "--batch", "2",
                     "-j", "1", *SHORT, "--set", "control.mpc.np=20", "-o", str(out), "-q")
    assert res.returncode == 0, res.stderr
    tuned = yaml.safe_load((out / "tuned.yaml").read_text())
    assert tuned["strategy"] == "pd"
    assert set(tuned["overrides"]) == {"control.mpc.np", "control.pd.w_rad_s", "control.pd.zeta"}
    assert tuned["overrides"]["control.mpc.np"] == 20
    info = json.loads((out / "tune.json").read_text())
    assert info["fixed"] == {"control.mpc.np": 20} and len(info["tunables"]) == 2
    assert tuned["overrides"]["control.pd.zeta"] == info["best"]["values"]["control.pd.zeta"]
    run = tmp_path / "suite"
    res = invoke_cli("suite", str(PAPER_CFG), "-n", "1", "--strategies", "pd", "--tuned", str(out), *SHORT,
                     "-o", str(run), "-q")
    assert res.returncode == 0, res.stderr
    with (run / "scenarios.csv").open() as fh:
        labels = {r["strategy"] for r in csv.DictReader(fh)}
    assert labels == {"pd", "pd+tuned"}


@pytest.mark.slow
def test_tune_prunes_by_the_median_and_keeps_only_finished_trials() -> None:
    """Pruning: a trial is stopped after a rung only when its objective so far is worse than the
    median of the trials finished before its batch at that rung (recomputed here from their runs),
    the defaults always finish, the best is a finished trial, and the runs saved are counted."""
    from flexctl.config.schema import config_mapping
    from flexctl.experiments import tune as tune_mod
    from flexctl.experiments.executor import ExecutorSpec
    from flexctl.experiments.suite import StrategyEntry, SuiteTask, run_suite_task, suite_scenarios
    from flexctl.config.schema import config_from_mapping
    from flexctl.config.overrides import Override

    sets = [SHORT[i + 1] for i in range(0, len(SHORT), 2)]
    data = config_mapping(PAPER_CFG)
    n, batch = 4, 2
    res = tune_mod.tune(data, "pd", sets, budget=14, scenarios=n, seed=1, batch=batch,
                        executor=ExecutorSpec("local", 1), source_file=str(PAPER_CFG))
    assert not res.default["pruned"] and res.default["scenarios"] == n
    assert not res.best["pruned"] and res.best["scenarios"] == n
    pruned = [t for t in res.trials if t["pruned"]]
    assert pruned, "no trial was pruned: the test shows nothing"
    assert res.to_dict()["runs"] == sum(t["scenarios"] for t in res.trials) < 14 * n
    train = suite_scenarios(config_from_mapping(dict(data), sets, source_file=str(PAPER_CFG)), "train", n)

    def partial(trial: dict, m: int) -> float:
        entry = StrategyEntry(f"pd#{trial['trial']}", "pd",
                              tuple(Override(tuple(k.split(".")), v).to_text() for k, v in trial["values"].items()))
        rows = [run_suite_task(SuiteTask(data, str(PAPER_CFG), tuple(sets), sc, entry)) for sc in train[:m]]
        return tune_mod.objective(rows, res_eps, res_cost)

    base = config_from_mapping(dict(data), sets)
    res_eps, res_cost = base.suite.eps_mm2, base.suite.divergence_cost_mm2
    for t in pruned:
        m = t["scenarios"]
        assert m < n
        before = [f for f in res.finished if f["trial"] < t["trial"] - t["trial"] % batch]
        assert len(before) >= tune_mod.PRUNE_STARTUP
        assert t["objective"] == pytest.approx(partial(t, m), rel=1e-12)
        assert t["objective"] > float(np.median([partial(f, m) for f in before]))


def test_every_declared_tunable_is_a_config_value() -> None:
    from flexctl.config.schema import config_from_mapping, config_mapping
    from flexctl.experiments.strategies import strategy_specs
    from flexctl.experiments.tune import _get

    data = config_mapping(PAPER_CFG)
    for spec in strategy_specs():
        for t in spec.tunables:
            for v in (t.low, t.high):
                cfg = config_from_mapping(data, [f"{t.key}={v}"])
                node = cfg.resolved()
                for part in t.key.split("."):
                    node = node[part]
                assert node == pytest.approx(v), (spec.name, t.key)
            if t.when is not None:  # a condition names a boolean option
                assert isinstance(_get(config_from_mapping(data, []), t.when), bool), (spec.name, t.when)


def test_a_tunable_of_an_option_is_searched_only_with_the_option_on() -> None:
    from flexctl.config.schema import config_from_mapping, config_mapping
    from flexctl.experiments.strategies import strategy_spec
    from flexctl.experiments.tune import active_tunables

    data = config_mapping(PAPER_CFG)
    tunables = strategy_spec("hierarchical-ff").tunables
    key = "control.mpc_ff.speed_offset_walk_std_rad_s"
    off = [t.key for t in active_tunables(config_from_mapping(data, []), tunables)]
    on = [t.key for t in active_tunables(config_from_mapping(data, ["control.mpc_ff.speed_offsets=true"]), tunables)]
    assert key not in off and on == [*off, key]


def test_an_interrupt_right_after_a_row_is_written_counts_that_row(tmp_path: Path, monkeypatch) -> None:
    """A signal between a run's row reaching the table and the run being counted: the manifest
    counts what the table holds (what --resume reads), not what the loop had counted."""
    from flexctl.io import sweep

    real = sweep.SweepTable.append

    def append_then_interrupt(self, cells):
        real(self, cells)
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep.SweepTable, "append", append_then_interrupt)
    out = tmp_path / "s"
    res = invoke_cli("suite", str(PAPER_CFG), "-n", "2", "--strategies", "pd", *SHORT, "-j", "1", "-q",
                     "--out", str(out))
    assert res.returncode == 130, res.stderr
    rows = list(csv.DictReader(open(out / "scenarios.csv", encoding="utf-8")))
    man = json.loads((out / "manifest.json").read_text())
    assert len(rows) == 1
    assert man["status"] == "interrupted" and man["finished"] == 1 and man["missing"] == 1


@pytest.mark.slow
def test_sigterm_keeps_the_finished_runs_and_resume_completes_them(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "s"
    args = ["suite", str(PAPER_CFG), "-n", "4", "--strategies", "pd,feedforward", *SHORT, "-j", "2", "-q",
            "--out", str(out)]
    env = {**os.environ, "FLEXCTL_DEBUG": "", "COLUMNS": "120"}
    proc = subprocess.Popen([sys.executable, "-m", "flexctl", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    table = out / "scenarios.csv"
    deadline = time.monotonic() + 300
    while not (table.is_file() and len(table.read_text().splitlines()) >= 3):  # header + 2 runs
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "--resume" in err and "Traceback" not in err
    man = json.loads((out / "manifest.json").read_text())
    kept = len(table.read_text().splitlines()) - 1
    assert man["status"] == "interrupted" and man["finished"] == kept and man["missing"] == 8 - kept
    res = invoke_cli(*args, "--resume")
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(open(table, encoding="utf-8")))
    assert sorted((r["scenario"], r["strategy"]) for r in rows) == sorted(
        (f"test-{i:04d}", s) for i in range(4) for s in ("pd", "feedforward"))
