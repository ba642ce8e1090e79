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
        assert "refusing to write into it" in r.err and str(mine) in r.err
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


def test_out_into_the_current_directory(cli, example, tmp_path, monkeypatch):
    """An output folder is never renamed once it exists: `--out .` inside it works."""
    out = tmp_path / "run"
    assert cli("simulate", example("inst-p12"), "--out", out).rc == 0
    monkeypatch.chdir(out)
    (out / "notes.txt").write_text("mine")
    assert cli("simulate", example("inst-p20"), "--out", ".").rc == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert "pbar = 20" in (out / "result.json").read_text()


def test_a_users_files_survive_every_rerun(cli, example, tmp_path):
    """simulate, plot, compare, reproduce and sweep-report replace their own files only:
    a user's file beside them (or in figures/) survives a rerun, and a file an earlier run
    wrote but this one does not (a format not asked for again) is removed."""
    run = tmp_path / "run"
    assert cli("simulate", example("inst-p12"), "--out", run, "-f", "mat", "--plot").rc == 0
    (run / "notes.txt").write_text("simulate")
    (run / "figures" / "notes.txt").write_text("figures")
    assert cli("simulate", example("inst-p20"), "--out", run).rc == 0
    assert (run / "notes.txt").read_text() == "simulate"
    assert (run / "figures" / "notes.txt").read_text() == "figures"
    assert not (run / "result.mat").exists()  # not written this time: stale, removed
    assert not (run / "figures" / "V.png").exists()  # figures of the pbar = 12 run
    assert cli("plot", run, "-k", "V", "-f", "png").rc == 0
    assert cli("plot", run, "-k", "bits", "-f", "png").rc == 0
    assert sorted(p.name for p in (run / "figures").iterdir()) == ["bits.png", "notes.txt"]

    cmp = tmp_path / "cmp"
    for _ in range(2):
        assert cli("compare", example("inst-p12"), "--horizon", "5", "--out", cmp).rc == 0
        (cmp / "notes.txt").write_text("compare")
    assert sorted(p.name for p in cmp.iterdir()) == ["compare.json", "compare.png", "notes.txt"]

    assert _leftovers(tmp_path) == []


def test_reproduce_rerun_keeps_a_users_file(tmp_path, monkeypatch):
    import bitrate_etc.report as report
    from bitrate_etc.report import reproduce

    results = report.run_scenarios()  # the default runs alone: the ensemble is not under test

    def run_ensemble(*args, meanwhile=None, **kwargs):  # type: ignore[no-untyped-def]
        if meanwhile is not None:  # its contract: called once with the default member's runs
            meanwhile(results)
        return report.Ensemble.of(results)

    monkeypatch.setattr(report, "run_ensemble", run_ensemble)
    out = tmp_path / "paper"
    reproduce(out, formats=("png",))
    (out / "notes.md").write_text("mine")
    (out / "runs" / "inst-p12" / "notes.md").write_text("mine too")
    reproduce(out, formats=("png",), write_runs=False)
    assert (out / "notes.md").read_text() == "mine"
    assert (out / "runs" / "inst-p12" / "notes.md").read_text() == "mine too"
    assert not (out / "runs" / "inst-p12" / "result.json").exists()  # --no-runs: stale
    assert not (out / "runs" / "inst-p20").exists()  # emptied folders go
    assert (out / "report.md").is_file() and (out / "figures" / "fig1.png").is_file()
    assert _leftovers(tmp_path) == []
