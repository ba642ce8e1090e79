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
