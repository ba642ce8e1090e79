"""``bitrate-etc node plant|sensor|controller|channel``: one process of a networked loop."""

from __future__ import annotations

from pathlib import Path

import typer

from ._app import app


@app.command("node")
def node_command(
    role: str = typer.Argument(..., help="plant, sensor, controller, channel or injector."),
    experiment: str = typer.Argument(..., help="Experiment file (TOML), the same on every host."),
    listen: str = typer.Option(..., "--listen", help="Local HOST:PORT to bind (UDP)."),
    peer: list[str] = typer.Option(
        [], "--peer", help="ROLE=HOST:PORT of a peer (repeatable; see docs/network.md)."
    ),
    clock: str = typer.Option("virtual", "--clock", help="virtual or wall."),
    speed: float = typer.Option(1.0, "--speed", help="Wall clock: simulated s per real s."),
    epoch: float = typer.Option(
        None, "--epoch", help="Wall clock: the real time (Unix s) of t0, the same everywhere."
    ),
    key_file: str = typer.Option(
        None, "--key-file", help="Pre-shared frame key (sensor, controller)."
    ),
    report: str = typer.Option(None, "--report", help="Write this process's report here."),
    seed: int = typer.Option(None, "--seed", help="The disturbance's seed (all processes)."),
    horizon: float = typer.Option(None, "--horizon", help="Override simulation.horizon (s)."),
    loss: float = typer.Option(0.0, "--loss", help="Channel: loss probability per frame."),
    duplication: float = typer.Option(
        0.0, "--duplication", help="Channel: duplication probability."
    ),
    reorder: float = typer.Option(0.0, "--reorder", help="Channel: reordering probability."),
    reorder_delay: float = typer.Option(
        0.0, "--reorder-delay", help="Channel: max extra delay (s)."
    ),
    bit_flips: float = typer.Option(
        0.0, "--bit-flips", help="Channel: bit-flip probability per bit."
    ),
    channel_seed: int = typer.Option(0, "--channel-seed", help="Channel: the faults' seed."),
    tag_bits: int = typer.Option(
        0, "--tag-bits", help="The frames' tag bits (plant, channel: the key's, when keyed)."
    ),
    recovery: bool = typer.Option(
        False,
        "--recovery",
        help="The recovery protocol (every process; virtual, or wall with the slot protocol).",
    ),
    rejoin: bool = typer.Option(
        False, "--rejoin", help="Controller: restarted, no state; resynchronise."
    ),
    standby: bool = typer.Option(
        False, "--standby", help="Controller, with --rejoin: warm up, take over on 'go' (stdin)."
    ),
    inject: int = typer.Option(0, "--inject", help="Injector: forged and replayed frames each."),
    inject_seed: int = typer.Option(0, "--inject-seed", help="Injector: its seed."),
    lookahead: float = typer.Option(
        None,
        "--lookahead",
        help="Wall clock, sensor: the lateness budget L (simulated s) certified beyond the "
        "next sample (default: 4 ms real times the speed, about the 95th percentile measured).",
    ),
    actuator: str = typer.Option(
        "arrival",
        "--actuator",
        help="Wall clock: the plant applies each x̂ at its real arrival (arrival, the honest "
        "trajectory) or at its model reception time r_k (model).",
    ),
    slot_policy: str = typer.Option(
        "latest",
        "--slot-policy",
        help="Wall clock, delayed design, honest actuator: the controller decodes each frame at "
        "the latest slot r <= t_k + T_M still ahead of it (latest, a playout buffer: the "
        "most time for the update to reach the plant) or at the first slot after it "
        "(earliest).",
    ),
) -> None:
    """Run one part of the loop as its own process.

    Example (two hosts, see docs/network.md):
    bitrate-etc node controller p12.toml --listen 0.0.0.0:7003 --peer channel=hostA:7004
    --peer plant=hostA:7001
    """
    from ..network.emulator import Faults
    from ..network.frame import FrameKey
    from ..network.processes import NodeOptions, parse_address, run_node

    peers = {}
    for p in peer:
        name, sep, addr = p.partition("=")
        if not sep:
            raise typer.BadParameter(f"{p!r} is not ROLE=HOST:PORT", param_hint="--peer")
        peers[name] = parse_address(addr, parameter="--peer")
    key = FrameKey(Path(key_file).read_bytes().strip()) if key_file else None
    opts = NodeOptions(
        role=role,
        experiment=experiment,
        listen=parse_address(listen, parameter="--listen"),
        peers=peers,
        clock=clock,
        speed=speed,
        epoch=epoch,
        key=key,
        faults=Faults(
            loss=loss,
            duplication=duplication,
            reorder=reorder,
            reorder_delay=reorder_delay,
            bit_flip_rate=bit_flips,
        ),
        channel_seed=channel_seed,
        seed=seed,
        report=report,
        horizon=horizon,
        tag_bits=tag_bits,
        recovery=recovery,
        rejoin=rejoin,
        standby=standby,
        inject=inject,
        inject_seed=inject_seed,
        lookahead=lookahead,
        actuator=actuator,
        slot_policy=slot_policy,
    )
    run_node(opts)
