"""The set-point guard (reversals, excursions; exit 9) and the MPC's set-point path box."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexctl.config.hw import HwConfig
from flexctl.control.strategy import Command, StrategyBase
from flexctl.errors import SafetyStop, SetpointGuardStop
from flexctl.hw.setup import make_bench
from flexctl.hw.emulator import SimulatedBench
from flexctl.hw.guard import SetpointGuard
from flexctl.hw.strategies import SetpointPath

R = math.radians


def _feed(guard: SetpointGuard, seq_deg, target_deg: float, segment: int = 1):
    prev = np.zeros(6)
    out = None
    for v in seq_deg:
        u = np.zeros(6)
        u[1] = R(v)
        tgt = np.zeros(6)
        tgt[1] = R(target_deg)
        out = guard.update(segment, u, tgt, np.zeros(6), prev) or out
        prev = u
    return out


def test_chatter_is_a_reversal_of_the_leg_size_and_trips_the_guard():
    g = SetpointGuard(10.0, 1e9)
    why = _feed(g, [-79.7, 6.3, -55.8, 5.7, -69.3], -30.0)
    assert g.report.largest_reversal_deg[1] == pytest.approx(6.3 + 79.7)  # the first way back, -79.7 -> 6.3
    assert g.report.reversals[1] == 4
    assert why is not None and "joint 2" in why and "reversed" in why


def test_a_monotone_move_has_no_reversal_and_an_overdrive_one_of_its_return():
    g = SetpointGuard(10.0, 10.0)
    assert _feed(g, np.linspace(0, 30, 16), 30.0) is None
    assert g.report.largest_reversal_deg[1] == 0.0 and g.report.largest_excursion_deg[1] == 0.0
    g = SetpointGuard(10.0, 10.0)
    assert _feed(g, [10, 20, 33, 31, 30], 30.0) is None  # leads 3 deg past, comes back
    assert g.report.largest_reversal_deg[1] == pytest.approx(3.0)
    assert g.report.largest_excursion_deg[1] == pytest.approx(3.0)


def test_an_excursion_beyond_the_path_trips_the_guard():
    g = SetpointGuard(1e9, 10.0)
    why = _feed(g, [10, 30, 45], 30.0)
    assert why is not None and "left its path by 15.0 deg" in why


class _Chatter(StrategyBase):
    """A strategy whose joint-2 set point flips +-40 deg every period after 10 periods."""

    name = "chatter"

    def reset(self, ctx) -> None:
        self.q0 = np.array(ctx.q0)

    def command(self, obs) -> Command:
        u = self.q0.copy()
        if obs.k > 10:
            u[1] += R(40.0) * (1 if obs.k % 2 else -1)
        return Command(u)


def test_bench_stops_a_chattering_strategy_with_a_hold_and_exit_9():
    hw = HwConfig()
    sim = SimulatedBench(hw, np.random.default_rng(0))
    res = make_bench(hw, _Chatter(), sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep).run(_Rows())
    assert res.status == "setpoint_guard" and res.exit_code == 9 == SetpointGuardStop.exit_code
    assert issubclass(SetpointGuardStop, SafetyStop)
    assert res.hold["sent"] and res.hold["verified"]
    # in the lead-in (target = start) the first +40 deg is already 40 deg off the path
    assert res.setpoints["largest_excursion_deg"] == pytest.approx(40.0, abs=0.1)
    assert "set-point guard: joint 2" in res.reason and "hold sent" in res.reason


class _Rows:
    def write(self, values) -> None:
        pass


def test_every_completed_run_reports_its_setpoints():
    hw = HwConfig()
    sim = SimulatedBench(hw, np.random.default_rng(0))
    res = make_bench(hw, "pd", sim.arm, sim.sensors, clock=sim.clock, sleep=sim.sleep).run(_Rows())
    assert res.status == "completed"
    d = res.to_dict()["setpoints"]
    # pd sends the targets: no reversal, and off the path by the pulse rounding only (half of 1/11.1 deg)
    assert d["largest_reversal_deg"] == 0.0 and d["largest_excursion_deg"] <= 0.5 / 11.111 + 1e-9


def test_path_box_keeps_the_previous_set_point_and_limits_the_back_off():
    path = SetpointPath(R(1.0), np.full(6, -R(80)), np.full(6, R(80)), 6, back=R(4.0))
    state = np.zeros(18)  # bias = state[12:18] = 0
    tgt = np.zeros(6)
    tgt[1] = R(30.0)
    b = path.bounds(tgt, state, np.zeros(6))
    assert b["u_lo"][1] == pytest.approx(-R(1.0)) and b["u_hi"][1] == pytest.approx(R(31.0))
    u = np.zeros(6)
    u[1] = R(20.0)
    b = path.bounds(tgt, state, u)  # the farthest so far: 20 deg -> no lower than 16
    assert b["u_lo"][1] == pytest.approx(R(16.0)) and b["u_hi"][1] == pytest.approx(R(31.0))
    u[1] = R(-5.0)  # a previous set point outside the box (a landing hold): the box widens to keep it
    b = path.bounds(tgt, state, u)
    assert b["u_lo"][1] == pytest.approx(R(-5.0))


@pytest.mark.slow
@pytest.mark.parametrize("family", ["slow", 1, 2])
def test_no_chatter_on_servos_it_was_not_tuned_on(family):
    """After bring-up: the issue's slow servo (6/s, 60 ms, 0.5 deg, 120 deg/s: 134 deg reversals
    before the box) and servo families drawn from the ranges (seeded): no reversal above 5 deg,
    no excursion beyond 1.5 deg, every true joint inside its limits."""
    from flexctl.config.schema import load_config
    from flexctl.hw.emulator import draw_servo_family
    from flexctl.hw.family_check import check_family

    from hw_bench_helpers import ROOT

    cfg = load_config(ROOT / "configs" / "learm.yaml")
    update = ({"servo_gain_1_s": 6.0, "motor_lag_s": 0.06, "deadband_deg": 0.5, "rate_limit_deg_s": 120.0}
              if family == "slow" else draw_servo_family(np.random.default_rng(family)))
    em = cfg.hw.emulator.model_copy(update=update)
    fc = check_family(cfg.model_copy(update={"hw": cfg.hw.model_copy(update={"emulator": em})}), (0,))
    r = fc.runs[0]
    assert r.status == "completed" and r.within_limits
    assert r.largest_reversal_deg <= 5.0 and r.largest_excursion_deg <= 1.5, r


@pytest.mark.slow
def test_a_servo_that_rings_on_its_own_lands_without_overshoot_with_its_drive_limited():
    """Drawn family 4 (joint 3: 24.5 /s, 62 ms lag, gain x lag 1.53, damping 0.41), seed 0:
    the default (the MPC keeps each servo's predicted drive inside its rate limit) against
    the same run without the drive limit. Measured: 10 of 12 segments within 0.1 deg and 1 %
    against 8, worst overshoot 0.54 % against 7.2 % (`pd`: 13.8 %)."""
    from flexctl.config.schema import load_config
    from flexctl.hw.emulator import draw_servo_family
    from flexctl.hw.family_check import check_family

    from hw_bench_helpers import ROOT

    cfg = load_config(ROOT / "configs" / "learm.yaml")
    em = cfg.hw.emulator.model_copy(update=draw_servo_family(np.random.default_rng(4)))
    hw = cfg.hw.model_copy(update={"emulator": em})
    limited = check_family(cfg.model_copy(update={"hw": hw}), (0,)).runs[0]
    free = hw.model_copy(update={"mpc": hw.mpc.model_copy(update={"drive_limit": False})})
    unlimited = check_family(cfg.model_copy(update={"hw": free}), (0,)).runs[0]
    assert limited.segments_ok >= 10 and limited.segments_ok > unlimited.segments_ok, (limited, unlimited)
    assert limited.worst_overshoot_pct <= 1.0 < unlimited.worst_overshoot_pct, (limited, unlimited)
    assert limited.worst_error_deg < limited.pd_worst_error_deg, limited
