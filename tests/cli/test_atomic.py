"""Nothing is half-written in --out: results appear whole or not at all."""

from __future__ import annotations

import pytest


def _leftovers(parent):
    return [p.name for p in parent.iterdir() if ".partial-" in p.name or ".old-" in p.name]


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_interrupted_write_leaves_no_output_folder(cli, example, tmp_path, monkeypatch, exc):
    import bitrate_etc.export as export

    def interrupted(result, path):
        path.write_bytes(b"half")  # a file is half written when the interruption comes
        raise exc("interrupted while writing")

    monkeypatch.setattr(export, "write_netcdf", interrupted)
    out = tmp_path / "run"
    r = cli("simulate", example("inst-p12"), "--out", out, "-f", "netcdf")
    assert r.rc == (130 if exc is KeyboardInterrupt else 1)
    assert not out.exists()
    assert _leftovers(tmp_path) == []


def test_interrupted_write_keeps_the_previous_output(cli, example, tmp_path, monkeypatch):
    import bitrate_etc.export as export

    out = tmp_path / "run"
    assert cli("simulate", example("inst-p12"), "--out", out).rc == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def interrupted(result, path):
        raise KeyboardInterrupt

    monkeypatch.setattr(export, "write_mat", interrupted)
    r = cli("simulate", example("inst-p20"), "--out", out, "-f", "mat")
    assert r.rc == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _leftovers(tmp_path) == []


def test_interrupted_plotting_leaves_no_output_folder(cli, example, tmp_path, monkeypatch):
    import bitrate_etc.plots as plots

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "save_standard_figures", interrupted)
    out = tmp_path / "run"
    r = cli("simulate", example("inst-p12"), "--out", out, "--plot")
    assert r.rc == 130
    assert not out.exists()
    assert _leftovers(tmp_path) == []


def test_interrupted_reproduce_leaves_no_output_folder(cli, tmp_path, monkeypatch):
    import bitrate_etc.report as report

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "_markdown", interrupted)
    out = tmp_path / "paper"
    r = cli("reproduce", "--out", out, "--no-runs")
    assert r.rc == 130
    assert not out.exists()
    assert _leftovers(tmp_path) == []
