"""``bitrate-etc network EXPERIMENT.toml --out DIR``: the loop over localhost UDP."""

from __future__ import annotations

import json
import sys

import typer

from ._app import app, state
from ._common import load_checked
from ._network_options import NetOptions, net_options


@app.command("network")
@net_options(seed_flag="--seed")
def network_command(
    experiment: str = typer.Argument(..., help="Experiment file (TOML)."),
    out: str = typer.Option(
        None,
        "--out",
        "-o",
        help="Folder for result.json, trajectory.csv, transmissions.csv, "
        "channel_log.csv, network.json.",
    ),
    *,
    net: NetOptions,
    kill_controller_after: int = typer.Option(
        None,
        "--kill-controller-after",
        help="SIGKILL the controller after it decoded N frames; it restarts and rejoins.",
    ),
    restart: str = typer.Option(
        "cold", "--restart", help="cold (a new process) or standby (started ahead, wall clock)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Run the plant, sensor, channel and controller as four processes on localhost.

    Exits 1 if a guarantee was violated, 2 if a process failed or the run timed out (the
    files are written all the same, with the data up to the failure).

    Example: bitrate-etc network examples/paper/inst-p12.toml --out runs/p12-net
    """
    from ..experiment import dump_experiment
    from ..network.launcher import NetworkOptions, run_network, write_network

    exp = load_checked(experiment)
    if net.key_file is None:
        print(
            "bitrate-etc: warning: this run is UNAUTHENTICATED (no --key-file): its frames and "
            "messages carry no tag, so a process that can send from a peer's address can forge "
            "them; make a key with `bitrate-etc key new FILE`",
            file=sys.stderr,
        )
    options = NetworkOptions(
        clock=net.clock,
        speed=net.speed,
        key_file=net.key_file,
        faults=net.faults,
        channel_seed=net.channel_seed,
        horizon=net.horizon,
        inject=net.inject,
        inject_seed=net.inject_seed,
        kill_controller_after=kill_controller_after,
        restart=restart,
        lookahead=net.lookahead,
        actuator=net.actuator,
        slot_policy=net.slot_policy,
    )
    run = run_network(experiment, options)
    if out is not None:
        write_network(run, out, dump_experiment(exp))
    result, s = run.result, run.result.summary
    bits = run.bits()
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "status": result.status,
                    "message": result.message,
                    "summary": s.to_dict(),
                    "network": run.summary(),
                },
                indent=1,
            )
        )
    else:
        typer.echo(
            f"{result.title or experiment}: {s.count} transmissions, {s.total_bits} payload "
            f"bits; {bits['data_frames']} DATA frames, {bits['data_frame_bits']} bits on the "
            f"channel ({bits['frame_overhead_bits_per_frame']} overhead bits per frame); "
            f"{result.status}" + (f"; written to {out}" if out else "")
        )
    late = run.lateness()
    if late is not None and not as_json:
        md = late["max_delay"]
        sent = len(run.sensor.get("transmissions", []))
        typer.echo(
            f"wall clock ({late['protocol']} decoding, actuator {run.options['actuator']}): "
            f"max a_k - t_k = {'-' if md is None else f'{md:.4g}'} s, T_M = {late['T_M']:.4g} s; "
            f"the guarantee suspended for {len(late['guarantee_suspended'])} frames (of "
            f"{sent} sent: {len(late['frames'])} decoded, "
            f"{len(run.sensor.get('abandoned', []))} given up)"
            + ("" if late["theorem_premises_hold"] else "; the theorem's premises failed")
        )
    rec = run.recovery()
    if rec is not None and not as_json:
        rmax = rec["recovery_time_max"]
        typer.echo(
            f"recovery: {rec['retransmissions']} retransmissions, "
            f"{rec['duplicates_reacknowledged']} duplicates re-acknowledged, "
            f"{len(rec['abandoned'])} frames given up (RESYNC), "
            f"{sum(rec['controller_refused'].values())} frames refused by the controller; "
            f"{len(rec['outages'])} outages"
            + ("" if rmax is None else f", the longest {1e3 * rmax:.4g} ms")
        )
    judged = run.judged()
    if judged["failures"] and not as_json:
        first = min(
            (f for f in judged["failures"] if f["first"] is not None),
            key=lambda f: f["first"],
            default=None,
        )
        if judged["undeclared"]:
            typer.echo(
                "judged: " + ", ".join(judged["undeclared"]) + " failed with no declared "
                "outage or suspended frame before: the guarantee broke while the run claimed it"
            )
        elif first is not None and first["interval"] is not None:
            iv = first["interval"]
            typer.echo(
                f"judged: every failed guarantee failed in or after a declared interval (the "
                f"first, {first['name']} at t = {first['first']:.6g}, {first['relation']} the "
                f"{iv['kind']} of seq {iv['seq']} from t = {float(iv['start']):.6g})"
            )
    refused = {
        r: (x or {}).get("refused_datagrams", 0) + (x or {}).get("dropped_queue_full", 0)
        for r, x in run.options.get("links", {}).items()
    }
    if any(refused.values()) and not as_json:
        typer.echo(
            "links: datagrams refused or dropped, by process: "
            + ", ".join(f"{r} {n}" for r, n in refused.items() if n)
            + " (network.json links)"
        )
    if late is not None and late["warning"]:
        print(f"bitrate-etc: warning: {late['warning']}", file=sys.stderr)
    if run.failure is not None:
        print(f"bitrate-etc: error: {result.message}", file=sys.stderr)
        state.exit_code = 2
    elif not result.success:
        print(f"bitrate-etc: {result.message}", file=sys.stderr)
        state.exit_code = 1
