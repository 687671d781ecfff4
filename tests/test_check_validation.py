"""`flexctl check` runs the validation of the command that would use the config (issue 26).

Reproductions: `check` said ok for a payload drop that `disturb` rejects; booleans passed as
integers (`--set sim.k_max=true` ran one sample); `cases.compute_delay.delay_s=1e9` was accepted
although 3600 s bounds every duration; a huge value printed as a 150-digit number.
"""

from __future__ import annotations

import re
from typing import Annotated, Optional

import pytest
from pydantic import Field

from flexctl.config import limits
from flexctl.config.base import StrictModel
from flexctl.config.loader import validate
from flexctl.errors import ConfigError, FlexctlError, InputError
from tests.conftest import PAPER_CFG

PAYLOAD = ("--set", "cases.apply=[payload]", "--set", "cases.payload.delta_kg=-1000")


def _problem(stderr: str) -> str:
    return [line for line in stderr.splitlines() if line.strip().startswith("- ")][0].strip()


def test_check_rejects_the_payload_drop_that_disturb_rejects_with_the_same_message(cli, tmp_path):
    chk = cli("check", str(PAPER_CFG), *PAYLOAD)
    dis = cli("disturb", str(PAPER_CFG), *PAYLOAD, "--strategies", "pd", "-q", "-o", str(tmp_path / "d"))
    assert chk.returncode == 2 and dis.returncode == 2, (chk.stderr, dis.stderr)
    assert "cases.payload.delta_kg" in chk.stderr
    assert _problem(chk.stderr) == _problem(dis.stderr)
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("key", ["sim.k_max", "control.mpc.np", "plan.seed"])
def test_a_boolean_is_not_an_integer(cli, key):
    r = cli("check", str(PAPER_CFG), "--set", f"{key}=true")
    assert r.returncode == 2, r.stderr
    assert f"{key}: got true (a boolean); expected a number" in r.stderr
    assert "nc (5) must not exceed np" not in r.stderr


def test_a_boolean_field_takes_only_true_or_false(cli):
    r = cli("check", str(PAPER_CFG), "--set", "control.mpc_ff.adaptive=1")
    assert r.returncode == 2, r.stderr
    assert "control.mpc_ff.adaptive: got '1'; expected true or false" in r.stderr


class _Model(StrictModel):
    n: Annotated[int, Field(ge=0)] = 1
    x: float = 0.0
    flag: bool = False
    maybe: Optional[int] = None
    items: list[int] = []
    hold_s: float = 1.0
    w_rad_s: float = 1.0
    mass_scale: float = 1.0


@pytest.mark.parametrize("data,needle", [
    ({"n": True}, "n: got true (a boolean); expected a number"),
    ({"x": False}, "x: got false (a boolean); expected a number"),
    ({"maybe": True}, "maybe: got true (a boolean)"),
    ({"items": [1, True]}, "items: got true (a boolean)"),
    ({"flag": 1}, "flag: got '1'; expected true or false"),
    ({"flag": "yes"}, "flag: got 'yes'; expected true or false"),
    ({"hold_s": 3600.5}, f"expected a duration of at most {limits.MAX_DURATION_S:g}"),
    ({"hold_s": "1e9"}, "hold_s: got 1e+09"),  # YAML 1.1 reads 1e9 as text; still a duration
    ({"mass_scale": 1e300}, "mass_scale: got 1e+300; expected a scale factor"),
    ({"w_rad_s": -1e7}, "w_rad_s: got -1e+07; expected a rate"),
])
def test_strict_types_and_bounds_in_every_model(data, needle):
    with pytest.raises(ConfigError) as exc:
        validate(data, _Model, "f.yaml")
    assert needle in str(exc.value)


def test_valid_values_still_pass():
    m = validate({"n": 3, "x": 2, "flag": True, "items": [1, 2], "hold_s": 3600, "w_rad_s": 1e6,
                  "mass_scale": "1.0e2"}, _Model, "f.yaml")
    assert (m.n, m.x, m.flag, m.items, m.hold_s, m.mass_scale) == (3, 2.0, True, [1, 2], 3600.0, 100.0)


def test_every_duration_is_bounded_compute_delay(cli):
    r = cli("check", str(PAPER_CFG), "--set", "cases.compute_delay.delay_s=1e9")
    assert r.returncode == 2, r.stderr
    assert "cases.compute_delay.delay_s: got 1e+09; expected a duration of at most 3600" in r.stderr


@pytest.mark.parametrize("setting", ["plant.link_mass_scale=1e300", "control.pd.w_rad_s=1e300"])
def test_huge_values_are_refused_with_short_numbers(cli, setting):
    r = cli("check", str(PAPER_CFG), "--set", setting)
    assert r.returncode == 2, r.stderr
    assert "1e+300" in r.stderr and "internal error" not in r.stderr
    assert max((len(m) for m in re.findall(r"\d+", r.stderr)), default=0) < 20


def test_short_number():
    assert limits.short_number(1e300) == "1e+300"
    assert limits.short_number(3600.0) == "3600"
    assert limits.short_number(10**40) == "1e+40"
    assert len(limits.short_number(10**5000)) < 60


def test_plan_with_an_unknown_method_is_an_input_error():
    import flexctl
    from flexctl.config.schema import load_config

    cfg = load_config(PAPER_CFG)
    for kw in ({"method": "zz"}, {"mode": "zz"}):
        with pytest.raises(InputError, match="expected one of") as exc:
            flexctl.plan(cfg, **kw)
        assert isinstance(exc.value, FlexctlError)


def test_reproduce_check_without_a_committed_reproduction_exits_2(cli, tmp_path):
    r = cli("reproduce", "--check", "--out", str(tmp_path / "none"))
    assert r.returncode == 2, r.stderr
    assert "no committed reproduction" in r.stderr
