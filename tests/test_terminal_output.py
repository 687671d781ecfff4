"""Names, paths and ports are printed with control characters escaped; tables keep values at 80 columns (issue 26)."""

from __future__ import annotations

import io

from rich.console import Console

from flexctl.cli.common import shown_text, table
from flexctl.cli.sweep import short_keys
from tests.conftest import PAPER_CFG

ESC = "\x1b"


def test_shown_text_escapes_control_characters_and_is_idempotent():
    s = f"a{ESC}[31mred\tb\nc\u202eé"
    out = shown_text(s)
    assert ESC not in out and "\t" not in out and "\n" not in out and "\u202e" not in out
    assert out == "a\\x1b[31mred\\tb\\nc\\u202eé"
    assert shown_text(out) == out


def test_a_config_path_with_escape_bytes_is_printed_escaped(tmp_path, cli):
    cfg = tmp_path / f"evil{ESC}[2J.yaml"
    cfg.write_text("robot: no-such-robot\n")
    r = cli("check", str(cfg))
    assert r.returncode == 2
    assert ESC not in r.stderr + r.stdout and "evil\\x1b[2J.yaml" in r.stderr


def test_a_regular_file_as_port_is_a_clear_error_and_no_log_is_announced(tmp_path, cli):
    port = tmp_path / "not-a-port"
    port.write_text("")
    out = tmp_path / "hw"
    sensors = [a for n in ("upper_arm", "forearm", "hand") for a in ("--sensor-port", f"{n}={port}")]
    r = cli("hw", str(PAPER_CFG.parent / "learm.yaml"), "--port", str(port), *sensors, "-o", str(out))
    assert r.returncode == 6, r.stderr
    assert "is a regular file, not a serial port" in r.stderr
    assert "log.csv" not in r.stderr and not out.exists()


def _render(t, width=80) -> str:
    buf = io.StringIO()
    Console(file=buf, width=width, color_system=None).print(t)
    return buf.getvalue()


def _column(text: str, i: int) -> str:
    """The fragments of column ``i`` of a one-row table, joined (a folded cell spans lines)."""
    body = [line for line in text.splitlines() if line.startswith("│")]
    return "".join(line.split("│")[i + 1].strip() for line in body)


def test_tables_keep_long_values_whole_at_80_columns():
    name = "hierarchical-ff-adaptive-long"
    value = "control.pd.w_rad_s=123.456789"
    t = table("noise", ["strategy", "terminal SSE (mm^2)", "min .. max", "vs pd", "worst joint SSE (deg^2)"],
              [[name, 1234.5678, "1.234e-03..5.678e+03", "12.345%", value]])
    text = _render(t)
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= 80
    assert _column(text, 0) == name and _column(text, 4) == value and _column(text, 2) == "1.234e-03..5.678e+03"


def test_sweep_keys_are_abbreviated_to_a_unique_suffix():
    assert short_keys(["control.pd.w_rad_s", "control.mpc.np"]) == {"control.pd.w_rad_s": "w_rad_s",
                                                                     "control.mpc.np": "np"}
    assert short_keys(["a.x", "b.x"]) == {"a.x": "a.x", "b.x": "b.x"}
