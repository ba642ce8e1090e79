"""Each command on the shipped examples: exit codes, outputs, files."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from bitrate_etc import __version__
from bitrate_etc.paper import SCENARIOS

NAMES = [s.name for s in SCENARIOS]


def test_version(cli):
    r = cli("--version")
    assert r.rc == 0
    assert r.out.strip() == f"bitrate-etc {__version__}"


@pytest.mark.parametrize("command", ["design", "simulate", "reproduce", "plot", "example"])
def test_every_command_has_help_with_an_example(cli, command):
    r = cli(command, "--help")
    assert r.rc == 0
    assert "Example: bitrate-etc" in r.out


def test_top_level_help_lists_commands(cli):
    r = cli("--help")
    assert r.rc == 0
    for command in ("design", "simulate", "reproduce", "plot", "example"):
        assert command in r.out


def test_network_and_node_share_their_network_options():
    """``network`` (the four processes) and ``node`` (one of them) take the same options of
    a networked loop, each with one default and one help (``cli/_network_options.py``);
    the faults' seed is ``network --seed`` and ``node --channel-seed``."""
    import typer.main

    from bitrate_etc.cli import app

    group = typer.main.get_command(app)
    ctx = typer.Context(group)

    def options(name: str) -> dict[str, tuple[object, str | None]]:
        command = group.get_command(ctx, name)  # type: ignore[attr-defined]
        return {
            p.opts[0]: (p.default, p.help) for p in command.params if p.param_type_name == "option"
        }

    network, node = options("network"), options("node")
    shared = {
        "--clock", "--speed", "--key-file", "--horizon", "--loss", "--duplication",
        "--reorder", "--reorder-delay", "--bit-flips", "--inject", "--inject-seed",
        "--lookahead", "--actuator", "--slot-policy",
    }  # fmt: skip
    assert shared <= set(network) & set(node)
    for flag in sorted(shared):
        assert network[flag] == node[flag], flag
    assert network["--seed"] == node["--channel-seed"]


def test_example_lists_scenarios(cli):
    r = cli("example")
    assert r.rc == 0
    for name in NAMES:
        assert name in r.out


@pytest.mark.parametrize("name", NAMES)
def test_example_prints_a_commented_loadable_file(cli, name, tmp_path):
    from bitrate_etc import load_experiment

    r = cli("example", name)
    assert r.rc == 0
    assert r.out.lstrip().startswith("#")  # commented
    tomllib.loads(r.out)
    p = tmp_path / "e.toml"
    p.write_text(r.out)
    load_experiment(p)


def test_example_unknown_name(cli):
    r = cli("example", "nope")
    assert r.rc == 2
    assert "nope" in r.err and "inst-p12" in r.err


@pytest.mark.parametrize("name", NAMES)
def test_design_json_on_every_example(cli, example, name):
    r = cli("design", example(name), "--json")
    assert r.rc == 0, r.err
    d = json.loads(r.out)
    assert d["pbar"] in (12, 20)
    assert all(a["ok"] for a in d["assumptions"])


def test_design_table(cli, example):
    r = cli("design", example("inst-p12"))
    assert r.rc == 0
    assert "Gamma1(1,1)" in r.out and "0.56985" in r.out


def test_design_reads_stdin(cli, example, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO(example("delayed-disturbed").read_text()))
    r = cli("design", "-", "--json")
    assert r.rc == 0, r.err
    assert abs(json.loads(r.out)["V0"] - 5.3942) < 5e-5


def test_simulate_reads_stdin_and_prints_json(cli, example, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO(example("inst-p20").read_text()))
    r = cli("simulate", "-", "--json")
    assert r.rc == 0, r.err
    d = json.loads(r.out)
    assert d["status"] == "success"
    # the command reports exactly what the library computes for the same file
    import bitrate_etc as be

    lib = be.simulate(be.load_experiment(example("inst-p20")))
    assert d["summary"]["count"] == lib.summary.count
    assert d["summary"]["total_bits"] == lib.summary.total_bits


def test_simulate_writes_csv_json_netcdf_mat(cli, example, tmp_path):
    out = tmp_path / "run"
    r = cli("simulate", example("delayed-disturbed"), "--out", out, "-f", "netcdf", "-f", "mat")
    assert r.rc == 0, r.err
    for f in ("result.json", "trajectory.csv", "transmissions.csv", "trajectory.nc", "result.mat"):
        assert (out / f).is_file(), f
    res = json.loads((out / "result.json").read_text())
    count = res["summary"]["count"]

    import pandas as pd

    # the files hold shortest round-trip floats: read them back exactly (pandas < 3 parses
    # with a faster, inexact float parser by default; pandas 3 parses exactly, and has
    # deprecated the option)
    exact: dict[str, str] = {}
    if int(pd.__version__.split(".")[0]) < 3:
        exact["float_precision"] = "round_trip"
    txs = pd.read_csv(out / "transmissions.csv", **exact)
    assert len(txs) == count
    assert {"k", "t", "r", "p", "p_lower", "bits", "payload"} <= set(txs.columns)
    np.testing.assert_allclose(txs["t"], [t["t"] for t in res["transmissions"]], rtol=0, atol=0)
    traj = pd.read_csv(out / "trajectory.csv", **exact)
    assert list(traj.columns[:2]) == ["t", "phase"]

    import xarray as xr

    with xr.open_dataset(out / "trajectory.nc", engine="h5netcdf") as ds:
        assert ds.sizes["k"] == count
        np.testing.assert_array_equal(ds["V"].values, traj["V"].values)
        np.testing.assert_array_equal(ds["tx_t"].values, txs["t"].values)

    from scipy.io import loadmat

    m = loadmat(out / "result.mat")
    np.testing.assert_array_equal(m["tx_t"].ravel(), txs["t"].values)
    np.testing.assert_array_equal(m["V"].ravel(), traj["V"].values)
    assert m["x"].shape == (len(traj), 2)


def test_simulate_plot_and_format_need_out(cli, example):
    for extra in (["--plot"], ["-f", "mat"]):
        r = cli("simulate", example("inst-p12"), *extra)
        assert r.rc == 2, extra
        assert "--out" in r.err


def test_simulate_rejects_an_unknown_format(cli, example, tmp_path):
    r = cli("simulate", example("inst-p12"), "--out", tmp_path / "o", "-f", "xlsx")
    assert r.rc == 2
    assert "xlsx" in r.err
    assert not (tmp_path / "o").exists()


def test_simulate_plot_then_plot_command(cli, example, tmp_path):
    out = tmp_path / "run"
    r = cli("simulate", example("delayed-sim2"), "--out", out, "--plot")
    assert r.rc == 0, r.err
    assert (out / "figures" / "overview.png").is_file()
    assert (out / "figures" / "cumulative.pdf").is_file()
    figs = tmp_path / "figs"
    r = cli("plot", out, "--out", figs, "-k", "V", "-k", "cumulative", "-f", "png")
    assert r.rc == 0, r.err
    assert sorted(p.name for p in figs.iterdir()) == ["V.png", "cumulative.png"]
    assert (figs / "V.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_default_writes_every_standard_figure(cli, example, tmp_path):
    from bitrate_etc.plots import STANDARD

    out = tmp_path / "run"
    assert cli("simulate", example("inst-p12"), "--out", out).rc == 0
    r = cli("plot", out, "-f", "png")  # PDFs: see test_simulate_plot_then_plot_command
    assert r.rc == 0, r.err
    names = {p.name for p in (out / "figures").iterdir()}
    assert names == {f"{k}.png" for k in STANDARD}


def test_plot_on_a_folder_that_is_not_a_result(cli, tmp_path):
    r = cli("plot", tmp_path)
    assert r.rc == 2
    assert "result.json" in r.err
    assert len(r.err.strip().splitlines()) == 1


def test_plot_unknown_kind(cli, tmp_path):
    r = cli("plot", tmp_path, "-k", "spectrum")
    assert r.rc == 2
    assert "spectrum" in r.err


def test_load_simulation_round_trips(cli, example, tmp_path):
    from bitrate_etc import load_experiment, simulate
    from bitrate_etc.export import load_simulation, write_simulation

    r0 = simulate(load_experiment(example("delayed-disturbed")))
    write_simulation(r0, tmp_path / "o")
    r1 = load_simulation(tmp_path / "o")
    assert r1.transmissions == r0.transmissions
    assert r1.summary == r0.summary
    assert r1.monitors == r0.monitors
    np.testing.assert_array_equal(r1.trajectory.de, r0.trajectory.de)
    assert r1.trajectory.phase == r0.trajectory.phase
    assert r1.design.T_M == r0.design.T_M
    assert r1.design.channel == r0.design.channel
    np.testing.assert_array_equal(
        r1.design.necessary_bits(np.array([0.0, 40.0])),
        r0.design.necessary_bits(np.array([0.0, 40.0])),
    )


def test_result_plot_every_kind(example):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from bitrate_etc import load_experiment, simulate
    from bitrate_etc.plots import KINDS, plot

    r = simulate(load_experiment(example("inst-p20")))
    for kind in KINDS:
        assert isinstance(plot(r, kind), Axes), kind
    assert isinstance(plot(r), Figure)
    with pytest.raises(ValueError, match="spectrum"):
        plot(r, "spectrum")
    import matplotlib.pyplot as plt

    plt.close("all")


def test_matplotlib_is_imported_only_when_plotting(example):
    code = (
        "import sys, bitrate_etc\n"
        "from bitrate_etc.cli import main\n"
        f"rc = main(['simulate', {str(example('inst-p12'))!r}, '--json'])\n"
        "assert rc == 0\n"
        "print('matplotlib' in sys.modules)\n"
    )
    src = str(Path(__file__).resolve().parents[2] / "src")
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": src, "PATH": "", "BITRATE_ETC_JIT": "1"},
        check=True,
    )
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_console_script_runs(example):
    """The installed entry point (subprocess: real exit codes, real stderr)."""
    src = str(Path(__file__).resolve().parents[2] / "src")
    code = "import sys; from bitrate_etc.cli import _entry; sys.argv[0] = 'bitrate-etc'; _entry()"
    bad = subprocess.run(
        [sys.executable, "-c", code, "design", "/nonexistent.toml"],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": src, "PATH": "", "BITRATE_ETC_JIT": "1"},
    )
    assert bad.returncode == 2
    assert re.fullmatch(r"bitrate-etc: error: .*no such file\n", bad.stderr)
