"""``hw probe --move`` tells a reversed servo from a reversed sensor (simulated time)."""

from __future__ import annotations

import numpy as np
import pytest

from flexctl.config.hw import HwConfig
from flexctl.hw.bringup import _probe_links, diagnose_signs
from flexctl.hw.emulator import SimulatedBench

SENSORS = {"upper_arm": 2, "forearm": 3, "hand": 4}


def _observed(servo_flip: dict[int, int], sensor_flip: dict[str, int]) -> dict:
    # a sensor on link L follows joints 2..L: the reading's direction is the product of both flips
    return {(n, j): sensor_flip[n] * servo_flip[j] for n, link in SENSORS.items() for j in range(2, link + 1)}


@pytest.mark.parametrize("servo, sensor", [(None, None), (2, None), (3, None), (4, None), (None, "upper_arm"),
                                           (None, "forearm"), (None, "hand"), (3, "hand")])
def test_diagnosis_names_the_flipped_part(servo, sensor):
    g = {j: -1 if j == servo else 1 for j in (2, 3, 4)}
    f = {n: -1 if n == sensor else 1 for n in SENSORS}
    servo_rev, sensor_rev, tie = diagnose_signs(_observed(g, f), list(SENSORS), [2, 3, 4])
    assert [j for j, r in servo_rev.items() if r] == ([] if servo is None else [servo])
    assert [n for n, r in sensor_rev.items() if r] == ([] if sensor is None else [sensor])
    assert not tie


def test_a_sensor_that_sees_one_joint_only_is_ambiguous():
    obs = {("upper_arm", 2): -1}  # nothing else moved: servo 2 or the sensor, one flip each
    _, _, tie = diagnose_signs(obs, ["upper_arm"], [2])
    assert tie


def _probe(emulator: dict):
    hw = HwConfig.model_validate({"emulator": emulator})
    sim = SimulatedBench(hw, np.random.default_rng(0))
    links, result = _probe_links(hw, sim.arm, sim.sensors, 5.0, lambda msg: None, clock=sim.clock, sleep=sim.sleep)
    assert result.status == "completed"
    return links


def test_probe_on_the_emulator_finds_a_reversed_servo_not_a_sensor():
    links = _probe({"servo_sign": [1, 1, -1, 1, 1, 1]})  # joint 3's servo turns the other way
    assert links["servos"]["reversed_joints"] == [3] and not links["servos"]["ambiguous"]
    assert not any(links[n]["sensor_reversed"] for n in SENSORS)
    assert all(links[n]["detected"] == link for n, link in SENSORS.items())


def test_probe_on_the_emulator_finds_a_reversed_sensor_not_a_servo():
    links = _probe({"reversed_sensors": ["forearm"]})
    assert links["servos"]["reversed_joints"] == []
    assert [n for n in SENSORS if links[n]["sensor_reversed"]] == ["forearm"]
    assert links["forearm"]["suggested_sign"] == -1
