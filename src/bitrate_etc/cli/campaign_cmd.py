"""``bitrate-etc campaign --out DIR``: a seeded random-plant campaign, run as a sweep."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import typer

from ._app import app, state


@app.command("campaign")
def campaign_command(
    out: str = typer.Option(
        ..., "--out", "-o", help="Folder of the campaign (created, or resumed)."
    ),
    plants: int = typer.Option(200, "--plants", help="Random plants to draw."),
    seed: int = typer.Option(2026, "--seed", help="Seed of the plant generator."),
    horizon: float = typer.Option(30.0, "--horizon", help="Horizon of every run (s)."),
    n_max: int = typer.Option(
        None,
        "--n-max",
        help="Largest state dimension drawn (classic 1..6, default 6; wide 1..8, default 8).",
    ),
    families: str = typer.Option(
        "classic",
        "--families",
        help="Plant generator: classic (the seeds of earlier campaigns) or wide (n up to 8, "
        "m up to n, fast, defective and marginal modes, bad units, random SPD weights, every "
        "disturbance signal, sampled sensing, every T_M rule and bit policy; "
        "docs/reliability.md).",
    ),
    workers: int = typer.Option(
        None, "--workers", "-w", help="Worker processes (default: the cores; 1: in-process)."
    ),
    scheduler: str = typer.Option(
        None, "--scheduler", help="Dask: 'local' or a scheduler address (tcp://host:8786)."
    ),
    timing: bool = typer.Option(
        False,
        "--timing",
        help="Also run every plant with the timing scheme (delays uniform in [0, gamma], "
        "gamma a seeded fraction of the design's admissible bound).",
    ),
) -> None:
    """Draw random plants, run each with every trigger and both quantizers, tabulate.

    Writes OUT/campaign.toml (a sweep over the experiment's sections; rerun it with
    `bitrate-etc sweep`), OUT/base.toml, the results in OUT/results/ and the outcome table
    in OUT/outcomes.md. Exits 1 when an accepted design aborts, violates a guarantee or
    raises an error (docs/reliability.md).

    Example: bitrate-etc campaign --plants 50 --seed 1 --out runs/campaign
    """
    from ..errors import InvalidExperiment
    from ..sweep import load_results, load_sweep, open_executor, run_sweep
    from ..sweep.campaign import (
        FAMILIES,
        CampaignSpec,
        outcome_markdown,
        outcome_table,
        write_campaign,
    )

    if families not in FAMILIES:
        raise InvalidExperiment(
            f"`--families` = {families!r} must be one of {', '.join(FAMILIES)}",
            parameter="--families",
        )
    top = 8 if families == "wide" else 6
    n_max = top if n_max is None else n_max
    if not 1 <= n_max <= top:
        raise InvalidExperiment(
            f"`--n-max` = {n_max} must lie in 1..{top} ({families} families)", parameter="--n-max"
        )
    if seed < 0:
        raise InvalidExperiment(f"`--seed` = {seed} must be >= 0", parameter="--seed")
    if not (math.isfinite(horizon) and horizon > 0):
        raise InvalidExperiment(
            f"`--horizon` = {horizon!r} must be a positive time (s)", parameter="--horizon"
        )
    if plants < 1:
        raise InvalidExperiment(f"`--plants` = {plants} must be at least 1", parameter="--plants")
    spec = CampaignSpec(
        seed=seed, plants=plants, horizon=horizon, n_max=n_max, timing=timing, families=families
    )
    folder = Path(out)
    sweep = load_sweep(write_campaign(spec, folder))
    with open_executor(workers, scheduler) as handle:
        print(
            f"bitrate-etc: campaign of {sweep.n_runs} runs ({plants} plants, seed {seed}) on "
            f"{handle.description}",
            file=sys.stderr,
        )
        outcome = run_sweep(sweep, folder / "results", executor=handle)
    runs, _, _ = load_results(folder / "results")
    table = outcome_table(runs)
    text = outcome_markdown(table)
    (folder / "outcomes.md").write_text(text, encoding="utf-8")
    typer.echo(text)
    failed = runs[runs["status"].isin(["violation", "error", "internal_error"])]
    for _, row in failed.head(10).iterrows():
        typer.echo(f"{row['run_id']} [{row['status']}] {row['message'][:300]}")
    typer.echo(f"{outcome.total} runs in {outcome.seconds:.3g} s; table in {folder}/outcomes.md")
    if len(failed):
        state.exit_code = 1
