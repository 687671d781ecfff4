"""`flexctl plot` never replaces a file flexctl did not write, lists its figures, plots every kind (issue 26).

Reproductions: a user's RUN_DIR/figures/fig11_joint1.png was replaced (rc 0); after `plot`, an
`--overwrite` of the folder was refused ("holds files flexctl did not write"); `plot` of a
`sweep` or `robust` folder exited 2 ("holds nothing flexctl can plot").
"""

from __future__ import annotations

import json

import pytest

from tests.conftest import PAPER_CFG

SIM = ["--set", "sim.k_max=20", "-q"]


@pytest.fixture(scope="module")
def compare_dir(tmp_path_factory):
    from tests.conftest import run_cli

    out = tmp_path_factory.mktemp("plot") / "cmp"
    r = run_cli("compare", str(PAPER_CFG), *SIM, "--strategies", "pd,hierarchical", "--no-sweep", "-o", str(out))
    assert r.returncode == 0, r.stderr
    return out


def _files(folder):
    return set(json.loads((folder / "manifest.json").read_text())["files"])


def test_plot_keeps_a_users_file_writes_beside_it_and_lists_its_figures(compare_dir, cli):
    mine = compare_dir / "figures" / "fig11_joint1.png"
    mine.parent.mkdir()
    mine.write_bytes(b"the user's own picture")
    r = cli("plot", str(compare_dir))
    assert r.returncode == 0, r.stderr
    assert mine.read_bytes() == b"the user's own picture"
    beside = compare_dir / "figures" / "fig11_joint1.flexctl.png"
    assert beside.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(mine) in r.stderr and str(beside) in r.stderr
    listed = _files(compare_dir)
    assert "figures/fig11_joint1.flexctl.png" in listed and "figures/fig11_joint1.png" not in listed
    assert "figures/fig09_terminal_3d.png" in listed
    # plotting again replaces its own figures, still never the user's
    r = cli("plot", str(compare_dir))
    assert r.returncode == 0 and mine.read_bytes() == b"the user's own picture"
    assert not (compare_dir / "figures" / "fig11_joint1.flexctl-2.png").exists()  # its own file: replaced
    # the user's file still blocks --overwrite (it is theirs); once it is moved away, --overwrite works
    r = cli("compare", str(PAPER_CFG), *SIM, "--strategies", "pd", "--no-sweep", "-o", str(compare_dir),
            "--overwrite")
    assert r.returncode == 2 and "fig11_joint1.png" in r.stderr
    mine.unlink()
    r = cli("compare", str(PAPER_CFG), *SIM, "--strategies", "pd", "--no-sweep", "-o", str(compare_dir),
            "--overwrite")
    assert r.returncode == 0, r.stderr
    assert not (compare_dir / "figures").exists()  # the plotted figures were flexctl's: replaced with the run


def test_plot_of_a_folder_without_manifest_needs_out(compare_dir, tmp_path, cli):
    import shutil

    run = tmp_path / "run"  # a strategy's run folder copied out: plottable, but no manifest of its own
    shutil.copytree(compare_dir / "pd", run)
    r = cli("plot", str(run))
    assert r.returncode == 2 and "no flexctl manifest.json" in r.stderr and not (run / "figures").exists()
    r = cli("plot", str(run), "--out", str(tmp_path / "figs"))
    assert r.returncode == 0 and (tmp_path / "figs" / "fig09_terminal_3d.png").is_file()


def test_plot_out_elsewhere_never_replaces_existing_files(compare_dir, tmp_path, cli):
    out = tmp_path / "figs"
    out.mkdir()
    (out / "fig09_terminal_3d.png").write_bytes(b"keep")
    r = cli("plot", str(compare_dir), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "fig09_terminal_3d.png").read_bytes() == b"keep"
    assert (out / "fig09_terminal_3d.flexctl.png").is_file()


@pytest.mark.parametrize("command,args,expected", [
    ("sweep", ["--grid", "control.pd.w_rad_s=20,30", "--strategies", "pd", "-j", "1"],
     "figures/sweep_control_pd_w_rad_s.png"),
    ("robust", ["-n", "2", "--strategies", "pd", "-j", "1"], "figures/robust_sse.png"),
])
def test_plot_draws_sweep_and_robust_folders(tmp_path, cli, command, args, expected):
    out = tmp_path / command
    r = cli(command, str(PAPER_CFG), *SIM, *args, "-o", str(out))
    assert r.returncode == 0, r.stderr
    fig = out / expected
    fig.unlink()
    r = cli("plot", str(out))
    assert r.returncode == 0, r.stderr
    assert fig.read_bytes()[:4] == b"\x89PNG" and expected in _files(out)
