"""The safe stop (docs/hardware.md, Safety behaviour): a hold move frame, not the action-group stop.

A stop at ten points of a move, for every bench strategy, in simulated time
(:class:`SimulatedBench`), on the config's emulator and on servo families drawn (seeded)
from the ranges the bench must serve. The reference is physical: an *ideal* hold, which
keeps the stale set point for the shortest time any host can (a one-servo frame on the
wire, the board's 20 ms ramp, half a PWM frame: 40 ms) and then commands the servo's own
position at the stop, simulated on a copy of the emulator's servos. No joint may move more
than 2 deg beyond that ideal hold's excursion, and the hold must be verified by read-back.
The old stop (Cmd 7) let the joints run on to the stale set points (35-80 deg past).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from flexctl.config.hw import HwConfig
from flexctl.config.schema import load_config
from flexctl.hw.setup import make_bench
from flexctl.hw.emulator import SimulatedBench, draw_servo_family
from flexctl.experiments.strategies import strategy_names

from hw_bench_helpers import ROOT

LEAD_IN_PERIODS = 50  # the config's lead_in_s = 1.0 s at 20 ms
STOP_PERIODS = [LEAD_IN_PERIODS + 3 * i for i in range(10)]  # 0 .. 0.54 s into the first move
IDEAL_DEAD_S = 0.040


class _Rows:
    def __init__(self) -> None:
        self.rows = 0

    def write(self, values) -> None:
        self.rows += 1


def _ideal_hold_excursion(servos, stale_command: np.ndarray, seconds: float = 1.5) -> np.ndarray:
    """Largest |q - q_stop| (rad) of the best possible hold, simulated on a copy of the servos."""
    s = copy.deepcopy(servos)
    p0, m0 = s.p.copy(), s.m.copy()
    worst = np.zeros(6)
    dt = 0.001
    for i in range(int(seconds / dt)):
        s.step(stale_command if i * dt < IDEAL_DEAD_S else m0, dt)
        worst = np.maximum(worst, np.abs(s.p - p0))
    return worst


def _stop_at(hw: HwConfig, strategy: str, k_stop: int, seed: int = 0):
    sim = SimulatedBench(hw, np.random.default_rng(seed))
    bench = make_bench(hw, strategy, sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep)
    rows, at_stop = _Rows(), {}

    def stop() -> bool:
        if rows.rows >= k_stop and not at_stop:
            at_stop["q"] = sim.physics.joints
            at_stop["ideal"] = _ideal_hold_excursion(sim.physics.servos, sim.physics.servo_command)
        return bool(at_stop)

    bench.stop_requested = stop
    res = bench.run(rows)
    after = []
    for _ in range(150):  # 1.5 s after the stop
        sim.sleep(0.01)
        after.append(sim.physics.joints)
    moved = np.abs(np.array(after) - at_stop["q"]).max(axis=0)
    return res, np.degrees(moved), np.degrees(at_stop["ideal"])


def _family_hw(seed: int | None) -> HwConfig:
    hw = load_config(ROOT / "configs" / "learm.yaml").hw
    if seed is None:
        return hw
    em = {**hw.emulator.model_dump(), **draw_servo_family(np.random.default_rng(seed))}
    return HwConfig.model_validate({**hw.model_dump(by_alias=True), "emulator": em})


def _check_family(seed: int | None) -> None:
    hw = _family_hw(seed)
    for strategy in strategy_names("bench"):
        for k in STOP_PERIODS:
            res, moved, ideal = _stop_at(hw, strategy, k)
            assert res.status == "interrupted" and res.exit_code == 7
            assert res.hold["sent"] and res.hold["verified"], res.hold
            assert np.all(moved <= ideal + 2.0), (seed, strategy, k, moved.round(2), ideal.round(2))


def test_hold_at_ten_points_of_a_move_on_the_config_emulator():
    _check_family(None)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hold_at_ten_points_of_a_move_on_drawn_servo_families(seed):
    _check_family(seed)


def test_hold_at_rest_does_not_move_the_arm():
    # stopped at rest after the lead-in's first moves: the hold is where the joints are (the offset
    # between sensor and set point, calibration error and sag, taken out)
    hw = _family_hw(None)
    res, moved, _ = _stop_at(hw, "hierarchical", 45)
    assert res.hold["verified"] and np.all(moved <= 0.5), moved.round(3)


def test_the_old_stop_would_have_run_on_to_the_stale_set_point():
    # what the hold replaces: Cmd 7 leaves the move running, so the joint reaches the stale target
    from flexctl.hw import learm

    hw = _family_hw(None)
    sim = SimulatedBench(hw, np.random.default_rng(0))
    sim.arm.write(learm.encode_move({5: 1500 + int(round(40 * 11.111))}, 20))  # joint 2 to about 40 deg
    sim.sleep(0.1)
    sim.arm.write(learm.encode_action_stop())
    sim.sleep(1.5)
    assert math.degrees(sim.physics.joints[1]) > 35.0
