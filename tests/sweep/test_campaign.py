"""The random-plant campaign through the sweep machinery: outcome table, CLI, exit code."""

from __future__ import annotations

from pathlib import Path

import pytest

from bitrate_etc.cli import main
from bitrate_etc.sweep import load_results, load_sweep, run_sweep
from bitrate_etc.sweep.campaign import CampaignSpec, outcome_markdown, outcome_table, write_campaign

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "reliability"


def test_small_campaign_has_no_abort_no_violation_no_error(tmp_path: Path) -> None:
    """A few dozen designs (8 plants x 3 triggers x 2 quantizers), in this process."""
    spec = CampaignSpec(seed=11, plants=8, horizon=20.0)
    sweep = load_sweep(write_campaign(spec, tmp_path / "c"))
    assert sweep.n_runs == 48
    run_sweep(sweep, tmp_path / "c" / "results")
    runs, _, _ = load_results(tmp_path / "c" / "results")
    table = outcome_table(runs)
    assert sum(o.runs for o in table) == 48
    assert sum(o.accepted for o in table) >= 30
    for o in table:
        assert o.violation == o.error == o.internal_error == 0, outcome_markdown(table)
    text = outcome_markdown(table)
    assert "| finite | hypercube |" in text and "rejected because" in text


def test_campaign_command_writes_the_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cmd"
    code = main(
        [
            "campaign",
            "--plants",
            "2",
            "--seed",
            "3",
            "--horizon",
            "10",
            "--out",
            str(out),
            "-w",
            "1",
        ]
    )
    text = capsys.readouterr().out
    assert code == 0, text
    assert (out / "outcomes.md").read_text(encoding="utf-8") in text
    assert (out / "campaign.toml").exists() and (out / "results" / "runs.parquet").exists()


@pytest.mark.parametrize(
    "name", ["finite-4state", "modal-3state", "timing-6state", "bounded-3state"]
)
def test_the_issue_plants_run_to_their_horizon(name: str) -> None:
    import bitrate_etc as be

    r = be.simulate(be.load_experiment(EXAMPLES / f"{name}.toml"))
    assert r.status == "success", r.message
    assert all(m.ok for m in r.monitors)
    assert r.trajectory.t[-1] == r.horizon == 30.0
    # the two roundings of x̂ agree to far below the check's 1e-6 (1.02e-6 of the current
    # ||x|| on timing-6state, 2.31e-6 on bounded-3state, before the scale was the largest
    # state of the trajectory)
    assert next(m for m in r.monitors if m.name == "controller_state").worst < 1e-7


def test_sampled_8state_plant_keeps_the_controller_state() -> None:
    """Campaign seed 2026, wide families: one long step of e^{M tau} mixed the coupling
    block's rounding into e^{Abar tau} (9.7e-4 of the state before the fix)."""
    import bitrate_etc as be

    r = be.simulate(be.load_experiment(EXAMPLES / "sampled-8state.toml"), grid=200)
    assert r.status == "success", r.message
    assert r.sensor_period == 0.1
    assert next(m for m in r.monitors if m.name == "controller_state").worst < 1e-9


def test_wide_families_draw_what_users_bring() -> None:
    """The wide generator's runs parse, cover its families and keep the classic seeds."""
    import numpy as np

    from bitrate_etc.experiment import parse_experiment
    from bitrate_etc.sweep.campaign import campaign_runs

    classic = campaign_runs(CampaignSpec(seed=7, plants=3))
    assert classic == campaign_runs(CampaignSpec(seed=7, plants=3, families="classic"))
    runs = campaign_runs(CampaignSpec(seed=5, plants=60, families="wide", n_max=8, timing=True))
    assert len(runs) == 60 * 7
    for r in runs:
        parse_experiment({"title": "wide", **r})
    ns = [len(r["plant"]["A"]) for r in runs]
    ms = [len(r["plant"]["B"][0]) for r in runs]
    assert max(ns) == 8 and any(m == n and n > 1 for m, n in zip(ms, ns, strict=True))
    eigs = [np.linalg.eigvals(np.array(r["plant"]["A"])) for r in runs[::7]]
    assert any(np.max(e.real) > 5 for e in eigs)  # fast modes
    assert any(np.max(np.abs(e.imag)) > 3 for e in eigs)  # fast oscillations
    sims = [r["simulation"] for r in runs]
    assert {"finite", "bounded", "delayed", "threshold"} == {s["trigger"] for s in sims}
    assert any("sensor_period" in s for s in sims)
    assert {"minimum", "max"} <= {s["bits"] for s in sims if isinstance(s["bits"], str)}
    assert any(isinstance(s["bits"], list) for s in sims)
    signals = {r["disturbance"].get("signal", "zero") for r in runs if r["disturbance"]["nu"] > 0}
    assert signals == {"zero", "rotating", "constant", "exosystem", "random"}
    t_ms = {str(r["channel"].get("T_M")) for r in runs if r["simulation"]["trigger"] == "delayed"}
    assert {"auto", "paper"} < t_ms
    delays = {r["channel"]["delay"] for r in runs if r["simulation"]["trigger"] == "threshold"}
    assert delays == {"uniform", "worst"}


def test_small_wide_campaign_has_no_violation_no_error(tmp_path: Path) -> None:
    spec = CampaignSpec(seed=3, plants=2, horizon=1.0, families="wide", n_max=4)
    sweep = load_sweep(write_campaign(spec, tmp_path / "w"))
    run_sweep(sweep, tmp_path / "w" / "results")
    runs, _, _ = load_results(tmp_path / "w" / "results")
    table = outcome_table(runs)
    for o in table:
        assert o.violation == o.error == o.internal_error == 0, outcome_markdown(table)


def test_a_plant_with_wide_rows_takes_long_steps_without_overflow() -> None:
    """Campaign seed 2052, wide families: the last step to the horizon at the ladder's
    coarsest level took e^(||A||inf h / 2) through math.exp (OverflowError, an internal
    error); now such a bound is +inf and certifies nothing, with no warning either."""
    import warnings

    import bitrate_etc as be

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = be.simulate(be.load_experiment(EXAMPLES / "wide-rows-8state.toml"))
    assert r.status == "success", r.message
    assert all(m.ok for m in r.monitors)
    assert r.trajectory.t[-1] == r.horizon
