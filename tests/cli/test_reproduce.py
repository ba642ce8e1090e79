"""`bitrate-etc reproduce`: Section VI from nothing, once, within the time budget."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

from bitrate_etc.paper import FACTS, PUBLISHED, SCENARIOS, Published


def test_reproduce_succeeds(reproduced):
    """Its time is measured by benchmarks/bench_reproduce.py, not here."""
    rc, out, err, _folder, _elapsed = reproduced
    assert rc == 0, err
    assert "Section VI reproduced" in out
    assert err == ""  # quiet when not on a terminal: no progress bar


def test_reproduce_writes_every_figure(reproduced):
    *_, folder, _ = reproduced
    for i in range(1, 6):
        png = folder / "figures" / f"fig{i}.png"
        pdf = folder / "figures" / f"fig{i}.pdf"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert pdf.read_bytes()[:5] == b"%PDF-"
        assert png.stat().st_size > 20_000  # a drawn figure, not an empty canvas


def test_report_lists_every_published_number_and_fact(reproduced):
    *_, folder, _ = reproduced
    md = (folder / "report.md").read_text()
    assert "**REPRODUCED**" in md
    edges = []
    for pub in PUBLISHED:
        (row,) = [line for line in md.splitlines() if line.startswith(f"| `{pub.key}` ")]
        if pub.trajectory_sensitive:  # default value, median, central 95 %, min-max, position
            assert row.count(" – ") >= 2, row
            phrases = ("inside the central 95 % range", "at the edge:", "**outside**")
            assert sum(p in row for p in phrases) == 1, row
            if "at the edge:" in row:
                edges.append(pub.key)
        else:
            assert "| yes |" in row, row
    assert edges == ["min_p12", "min_delayed"]
    for fact in FACTS:
        assert f"| `{fact.key}` " in md
    for i in range(1, 6):
        assert f"](figures/fig{i}.png)" in md
    assert "bitrate-etc 0." in md
    assert "**Headline**: design constants 7/7; trajectory numbers " in md
    for sc in SCENARIOS:
        assert f"experiments/{sc.name}.toml" in md
        assert (folder / "experiments" / f"{sc.name}.toml").is_file()
        assert (folder / "runs" / sc.name / "result.json").is_file()
    data = json.loads((folder / "report.json").read_text())
    assert data["success"] is True
    assert data["failures"] == []
    assert len(data["ensemble"]["members"]) == 300
    by = {c["key"]: c for c in data["numbers"]}
    assert by["count_p12"]["ensemble"]["median"] == 18
    assert len(by["count_p12"]["ensemble"]["values"]) == 300
    assert by["P11"]["ensemble"] is None and by["P11"]["deterministic"] is True
    assert by["min_p12"]["placement"]["position"] == "edge"
    # the machine that computed it: the BLAS library and the kernel it ran
    env = data["environment"]
    assert env["blas"] and all(b["kernel"] and b["version"] for b in env["blas"])
    assert env["numpy"] and env["scipy"] and env["python"] and env["cpu"]
    assert data["verdict"] == {"central": 0.95, "confidence": 0.99, "fence": 3.0, "rare": 0.05}


def test_the_headline_holds_verdicts_only(reproduced):
    """The headline says what every machine finds (the verdicts over the ensemble, with its
    sampling error); the default run's own values are in the report, not in it."""
    rc, out, *_ = reproduced
    assert rc == 0
    line = out.splitlines()[0]
    assert line.startswith(
        "Section VI reproduced: design constants 7/7; trajectory numbers 6/9 inside the "
        "ensemble's central 95 % range, 2 at its edge, 1 outside it; the paper's statements: "
        "4/4 hold on more than 5 % of the runs; guarantees 10200/10200 on 1500 runs; "
    ), line
    assert "default run" not in line
    # items outside the ensemble are listed, with the distance (reported, not gated)
    listed = [x for x in out.splitlines() if x.startswith("  not reproduced (reported, not")]
    assert [x.split(": ", 1)[1].split(" ", 1)[0] for x in listed] == ["mean_delayed"]
    assert "paper 1.8182 lies outside the ensemble: 0.0" in listed[0]
    assert " below its least run (1.8" in listed[0] and ", beyond its outer fence (1.8" in listed[0]


def test_the_numbers_we_know(reproduced):
    *_, folder, _ = reproduced
    data = json.loads((folder / "report.json").read_text())
    ours = {c["key"]: c["ours"] for c in data["numbers"]}
    # counts are trajectory-sensitive (docs/numerics.md): judged over the ensemble, and at
    # the default run exactly what simulate() gives for the shipped file on this machine
    import bitrate_etc as be
    from bitrate_etc.paper import scenario_path

    for key, name in (
        ("count_p12", "inst-p12"),
        ("count_p20", "inst-p20"),
        ("count_delayed", "delayed-disturbed"),
    ):
        # one machine, one kernel: the default run is simulate()'s, bit for bit
        assert ours[key] == be.simulate(be.load_experiment(scenario_path(name))).summary.count
    assert abs(ours["gamma1_nodist"] - 0.5699) < 5e-5


def test_a_missed_design_constant_fails_with_its_name(monkeypatch, tmp_path):
    """Exit 1 and say which when a deterministic published number is not matched."""
    import bitrate_etc.report as report
    from bitrate_etc.cli import main

    results = report.run_scenarios()
    wrong = Published("P11", None, "P[0,0]", 3.0, 5e-5, "test", "test")
    monkeypatch.setattr(report, "PUBLISHED", (*PUBLISHED, wrong))
    monkeypatch.setattr(report, "run_ensemble", lambda *a, **k: report.Ensemble.of(results))
    monkeypatch.setattr(report, "draw_paper_figures", lambda *a, **k: [])  # not under test
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(["reproduce", "--out", str(tmp_path / "p"), "--no-runs"])
    assert rc == 1
    assert "NOT reproduced" in so.getvalue()
    assert "P11 (P[0,0], design): ours 2.25, paper 3" in se.getvalue()
    md = (tmp_path / "p" / "report.md").read_text()
    assert "**NOT REPRODUCED**" in md


def test_a_count_outside_the_ensemble_is_reported_not_gated(monkeypatch, tmp_path):
    import bitrate_etc.report as report
    from bitrate_etc.cli import main

    results = report.run_scenarios()
    wrong = Published("count_p12", "inst-p12", "transmissions in [0, 40]", 30, 2, "test", "test")
    monkeypatch.setattr(report, "PUBLISHED", (*PUBLISHED, wrong))
    monkeypatch.setattr(report, "run_ensemble", lambda *a, **k: report.Ensemble.of(results))
    monkeypatch.setattr(report, "draw_paper_figures", lambda *a, **k: [])
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(["reproduce", "--out", str(tmp_path / "p"), "--no-runs"])
    assert rc == 0, se.getvalue()
    n = results["inst-p12"].summary.count
    assert f"paper 30 lies outside the ensemble: {30 - n} above its greatest run ({n})" in (
        so.getvalue()
    )
    md = (tmp_path / "p" / "report.md").read_text()
    assert f"**outside** the ensemble, {30 - n} above it" in md


def test_compare_checks_facts_and_guarantees(scenario_results, ensemble_runs):
    import dataclasses

    from bitrate_etc.report import Ensemble, MemberSummary
    from bitrate_etc.report import check_against_paper as compare

    results = dict(scenario_results)
    rep = compare(results, ensemble_runs)
    assert rep.success
    # every trajectory-sensitive number and fact carries its value at every member
    sens = [c for c in rep.numbers if c.key.startswith(("count", "mean", "min"))]
    assert sens and all(len(c.ensemble.values) == 300 for c in sens)
    assert all(c.ensemble is None for c in rep.numbers if c not in sens)
    assert all(len(f.ensemble) == 300 for f in rep.facts)
    # Sim2 sending what Sim1 sends breaks the Fig. 5b fact: reported as not reproduced,
    # and not gated
    swapped = dict(results, **{"delayed-sim2": results["delayed-sim1"]})
    one = compare(swapped, Ensemble.of(swapped))
    assert one.success
    (fact,) = [f for f in one.facts if f.key == "sim2_vs_sim1"]
    assert fact.share == "edge"  # one run that fails says little: at the edge of 5 %
    failing = dataclasses.replace(
        ensemble_runs,
        default=swapped,
        summaries=tuple(
            dataclasses.replace(s, facts={**s.facts, "sim2_vs_sim1": (False, "")})
            for s in ensemble_runs.summaries
        ),
    )
    rare = compare(swapped, failing)
    assert rare.success
    (line,) = [x for x in rare.not_reproduced() if x.startswith("sim2_vs_sim1")]
    assert line.endswith("holds on fewer than 5 % of the runs (0 of 300)")
    # a failed monitor is a failed guarantee, at the default run or at another member
    bad = dataclasses.replace(
        results["inst-p12"],
        monitors=tuple(dataclasses.replace(m, ok=False) for m in results["inst-p12"].monitors),
    )
    rep3 = compare(dict(results, **{"inst-p12": bad}), ensemble_runs)
    assert not rep3.success
    assert any(f.startswith("guarantee performance failed on inst-p12") for f in rep3.failures())
    broken = dataclasses.replace(
        ensemble_runs,
        summaries=(
            *ensemble_runs.summaries[:7],
            MemberSummary.of(dict(results, **{"inst-p12": bad})),
            *ensemble_runs.summaries[8:],
        ),
    )
    rep4 = compare(results, broken)
    assert not rep4.success
    (line,) = [f for f in rep4.failures() if f.startswith("guarantee performance")]
    assert "(1 of 300 runs: x0 perturbed #3)" in line


def test_reproduce_library_call(tmp_path):
    from bitrate_etc.paper import ensemble
    from bitrate_etc.report import reproduce

    calls = []
    rep = reproduce(
        tmp_path / "r",
        progress=lambda d, t, w: calls.append((d, t, w)),
        write_runs=False,
        formats=("png",),
        members=ensemble()[:6],  # the progress and the files, not the verdicts
        workers=2,
    )
    assert rep.success
    assert calls[-1][0] == calls[-1][1]  # finished
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    assert not (tmp_path / "r" / "runs").exists()
    assert Path(rep.figures[0]).is_file()


def test_progress_bar_on_a_terminal(cli, monkeypatch, tmp_path):
    """On a terminal the CLI draws a rich progress bar on stderr, fed by reproduce()."""
    import sys

    import bitrate_etc.report as report

    seen = []

    def fake(out_dir, *, progress=None, write_runs=True, workers=None):
        for i, what in enumerate(["simulating inst-p12", "drawing Fig. 1", "done"]):
            progress(i, 2, what)
            seen.append(what)
        return report.ReproductionResult(None, (), (), ())

    monkeypatch.setattr(report, "reproduce", fake)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    r = cli("reproduce", "--out", tmp_path / "p")
    assert r.rc == 0
    assert seen == ["simulating inst-p12", "drawing Fig. 1", "done"]
    assert "Section VI reproduced" in r.out
