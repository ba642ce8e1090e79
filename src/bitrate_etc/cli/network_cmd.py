"""``bitrate-etc network EXPERIMENT.toml --out DIR``: the loop over localhost UDP."""

from __future__ import annotations

import json
import sys

import typer

from ._app import app, state
from ._common import load_checked


@app.command("network")
def network_command(
    experiment: str = typer.Argument(..., help="Experiment file (TOML)."),
    out: str = typer.Option(
        None,
        "--out",
        "-o",
        help="Folder for result.json, trajectory.csv, transmissions.csv, "
        "channel_log.csv, network.json.",
    ),
    clock: str = typer.Option("virtual", "--clock", help="virtual (deterministic) or wall."),
    speed: float = typer.Option(1.0, "--speed", help="Wall clock: simulated s per real s."),
    key_file: str = typer.Option(None, "--key-file", help="Pre-shared key: authenticated frames."),
    loss: float = typer.Option(0.0, "--loss", help="Loss probability per frame."),
    duplication: float = typer.Option(0.0, "--duplication", help="Duplication probability."),
    reorder: float = typer.Option(0.0, "--reorder", help="Reordering probability."),
    reorder_delay: float = typer.Option(0.0, "--reorder-delay", help="Max extra delay (s)."),
    bit_flips: float = typer.Option(0.0, "--bit-flips", help="Bit-flip probability per bit."),
    seed: int = typer.Option(0, "--seed", help="The channel's seed (faults)."),
    inject: int = typer.Option(
        0, "--inject", help="A fifth process sends this many forged and as many replayed frames."
    ),
    inject_seed: int = typer.Option(0, "--inject-seed", help="The injector's seed."),
    kill_controller_after: int = typer.Option(
        None,
        "--kill-controller-after",
        help="SIGKILL the controller after it decoded N frames; it restarts and rejoins.",
    ),
    restart: str = typer.Option(
        "cold", "--restart", help="cold (a new process) or standby (started ahead, wall clock)."
    ),
    horizon: float = typer.Option(None, "--horizon", help="Override simulation.horizon (s)."),
    lookahead: float = typer.Option(
        None,
        "--lookahead",
        help="Wall clock: the lateness budget L (simulated s) the sampled sensor certifies "
        "beyond the next sample (default: 4 ms real times the speed, about the 95th "
        "percentile measured; 0 for a delayed design on the honest actuator, whose T_M "
        "is the budget) (docs/network.md).",
    ),
    actuator: str = typer.Option(
        "arrival",
        "--actuator",
        help="Wall clock: the plant applies each x̂ at its real arrival (arrival, the honest "
        "trajectory; a delayed design is decoded at a slot after the arrival and the "
        "guarantee holds when every a_k - t_k <= T_M) or at its model reception time r_k "
        "(model).",
    ),
    slot_policy: str = typer.Option(
        "latest",
        "--slot-policy",
        help="Wall clock, delayed design, honest actuator: the controller decodes each frame at "
        "the latest slot r <= t_k + T_M still ahead of it (latest, a playout buffer: the "
        "most time for the update to reach the plant) or at the first slot after it "
        "(earliest).",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Run the plant, sensor, channel and controller as four processes on localhost.

    Exits 1 if a guarantee was violated (the files are written all the same).

    Example: bitrate-etc network examples/paper/inst-p12.toml --out runs/p12-net
    """
    from ..experiment import dump_experiment
    from ..network.emulator import Faults
    from ..network.launcher import run_network, write_network

    exp = load_checked(experiment)
    faults = Faults(
        loss=loss,
        duplication=duplication,
        reorder=reorder,
        reorder_delay=reorder_delay,
        bit_flip_rate=bit_flips,
    )
    run = run_network(
        experiment,
        clock=clock,
        speed=speed,
        key_file=key_file,
        faults=faults,
        channel_seed=seed,
        horizon=horizon,
        inject=inject,
        inject_seed=inject_seed,
        kill_controller_after=kill_controller_after,
        restart=restart,
        lookahead=lookahead,
        actuator=actuator,
        slot_policy=slot_policy,
    )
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
        typer.echo(
            f"wall clock ({late['protocol']} decoding, actuator {run.options['actuator']}): "
            f"max a_k - t_k = {'-' if md is None else f'{md:.4g}'} s, T_M = {late['T_M']:.4g} s; "
            f"{len(late['guarantee_suspended'])} of {len(late['frames'])} frames with the "
            "guarantee suspended"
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
    if late is not None and late["warning"]:
        print(f"bitrate-etc: warning: {late['warning']}", file=sys.stderr)
    if not result.success:
        print(f"bitrate-etc: {result.message}", file=sys.stderr)
        state.exit_code = 1
