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

    def interrupted(results, folder, **k):
        folder.mkdir(parents=True)
        (folder / "fig1.png").write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "draw_paper_figures", interrupted)
    out = tmp_path / "paper"
    r = cli("reproduce", "--out", out, "--no-runs")
    assert r.rc == 130
    assert not out.exists()
    assert _leftovers(tmp_path) == []


def test_out_never_replaces_a_folder_that_is_not_ours(cli, example, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious")
    for args in (
        ["simulate", example("inst-p12"), "--out", mine],
        ["reproduce", "--out", mine, "--no-runs"],
    ):
        r = cli(*args)
        assert r.rc == 2, args
        assert "refusing to replace" in r.err and str(mine) in r.err
        assert (mine / "notes.txt").read_text() == "precious"
    afile = tmp_path / "afile"
    afile.write_text("x")
    r = cli("simulate", example("inst-p12"), "--out", afile)
    assert r.rc == 2 and "not a folder" in r.err
    assert _leftovers(tmp_path) == []


def test_out_replaces_its_own_output_and_an_empty_folder(cli, example, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    assert cli("simulate", example("inst-p12"), "--out", out).rc == 0
    first = (out / "result.json").read_text()
    assert cli("simulate", example("inst-p20"), "--out", out).rc == 0
    assert (out / "result.json").read_text() != first
    assert _leftovers(tmp_path) == []


def test_out_refuses_the_current_directory(cli, example, tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert cli("simulate", example("inst-p12"), "--out", out).rc == 0
    monkeypatch.chdir(out)
    r = cli("simulate", example("inst-p12"), "--out", ".")
    assert r.rc == 2 and "current directory" in r.err
    assert (out / "result.json").is_file()
