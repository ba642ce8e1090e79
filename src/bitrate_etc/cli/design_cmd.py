"""``bitrate-etc design EXPERIMENT.toml``: every constant of the paper, every check."""

from __future__ import annotations

import json
import math

import typer

from ._app import app
from ._common import load_checked


@app.command("design")
def design_command(
    experiment: str = typer.Argument(..., help="Experiment file (TOML), or - for stdin."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Compute the design of an experiment and check every assumption of the paper.

    Example: bitrate-etc design examples/paper/inst-p12.toml --json
    """
    from ..build import design_from_experiment

    exp = load_checked(experiment)
    d = design_from_experiment(exp)
    if as_json:
        typer.echo(json.dumps(d.to_dict(), indent=1, allow_nan=False))
        return
    from rich.console import Console
    from rich.table import Table

    con = Console(highlight=False)
    con.print(f"[bold]{d.title or experiment}[/bold]  (trigger = {d.trigger}, n = {d.n})")
    t = Table(show_header=True, header_style="bold")
    t.add_column("symbol")
    t.add_column("value", justify="right")
    t.add_column("where")

    def f(x: float) -> str:
        return "inf" if math.isinf(x) else f"{x:.6g}"

    ctl = exp.controller
    how_K = "controller.K" if ctl.K is not None else ("from " + ("poles" if ctl.poles else "lqr"))
    rows = [
        ("K", str([[float(f"{v:.6g}") for v in r] for r in d.K.tolist()]), how_K),
        ("P", str([[round(v, 4) for v in r] for r in d.P.tolist()]), "(6)"),
        ("beta", f(d.beta), "(7)"),
        ("W", f(d.W), "(15a)"),
        ("w", f(d.w), "Lemma IV.1"),
        ("theta", f(d.theta), "Lemma IV.1"),
        ("c", f(d.c), "Lemma IV.1"),
        ("c1", f(d.c1), "Lemma IV.1"),
        ("c2", f(d.c2), "Lemma IV.1"),
        ("V0", f(d.V0), "(15b)"),
        ("Gamma1(1,1)", f(d.gamma1), "(17)"),
        ("T", f(d.T), "(18)"),
        ("T*", f(d.T_star), "Section V"),
        ("T_M", f(d.T_M), "Assumption (A)"),
        ("pbar", str(d.pbar), "(23)"),
        ("eps(t0)", f(d.eps0), "(16)"),
        ("b(t0)", f(d.b0), "(14)"),
        ("necessary rate", f(d.necessary_rate_bps) + " bit/s", "Prop. III.2"),
        ("sufficient rate", f(d.sufficient_rate_bps) + " bit/s", "Cor. IV.4"),
    ]
    for r in rows:
        t.add_row(*r)
    con.print(t)
    if d.trigger == "delayed":
        con.print(f"T_M = {f(d.T_M)} s, rule: {d.T_M_rule}", soft_wrap=True)
    a = Table(show_header=True, header_style="bold", title="assumptions")
    for col in ("check", "rule", "value", "limit", "verdict"):
        a.add_column(col)
    for c in d.checks:
        a.add_row(
            c.name, c.rule, f(c.value), f"{c.relation} {f(c.limit)}", "ok" if c.ok else "FAILS"
        )
    con.print(a)
