"""``bitrate-etc node plant|sensor|controller|channel``: one process of a networked loop."""

from __future__ import annotations

import sys

import typer

from ._app import app
from ._network_options import NetOptions, net_options


@app.command("node")
@net_options(seed_flag="--channel-seed")
def node_command(
    role: str = typer.Argument(..., help="plant, sensor, controller, channel or injector."),
    experiment: str = typer.Argument(..., help="Experiment file (TOML), the same on every host."),
    listen: str = typer.Option(..., "--listen", help="Local HOST:PORT to bind (UDP)."),
    peer: list[str] = typer.Option(
        [], "--peer", help="ROLE=HOST:PORT of a peer (repeatable; see docs/network.md)."
    ),
    *,
    net: NetOptions,
    epoch: float = typer.Option(
        None, "--epoch", help="Wall clock: the real time (Unix s) of t0, the same everywhere."
    ),
    report: str = typer.Option(None, "--report", help="Write this process's report here."),
    seed: int = typer.Option(None, "--seed", help="The disturbance's seed (all processes)."),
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
    halt_after: int = typer.Option(
        None,
        "--halt-after",
        help="Controller: stop (SIGSTOP) once N frames are decoded, for a kill at exactly N "
        "(the launcher's --kill-controller-after).",
    ),
    session: str = typer.Option(
        None,
        "--session",
        help="The run's session id (hex; the same for every process; `bitrate-etc key "
        "session`). Required with --key-file.",
    ),
) -> None:
    """Run one part of the loop as its own process.

    Example (two hosts, see docs/network.md):
    bitrate-etc node controller p12.toml --listen 0.0.0.0:7003 --peer channel=hostA:7004
    --peer plant=hostA:7001
    """
    from ..network.keys import load_key, parse_session
    from ..network.node import NodeOptions, parse_address
    from ..network.processes import run_node

    peers = {}
    for p in peer:
        name, sep, addr = p.partition("=")
        if not sep:
            raise typer.BadParameter(f"{p!r} is not ROLE=HOST:PORT", param_hint="--peer")
        peers[name] = parse_address(addr, parameter="--peer")
    key = load_key(net.key_file) if net.key_file else None
    if key is None and role != "injector":
        print(
            f"bitrate-etc: warning: the {role} runs UNAUTHENTICATED (no --key-file): anyone "
            "who can send from a peer's address can forge its frames and messages; make a "
            "key with `bitrate-etc key new FILE`",
            file=sys.stderr,
        )
    opts = NodeOptions(
        role=role,
        experiment=experiment,
        listen=parse_address(listen, parameter="--listen"),
        peers=peers,
        clock=net.clock,
        speed=net.speed,
        epoch=epoch,
        key=key,
        session=parse_session(session) if session else b"",
        faults=net.faults,
        channel_seed=net.channel_seed,
        seed=seed,
        report=report,
        horizon=net.horizon,
        tag_bits=tag_bits,
        recovery=recovery,
        rejoin=rejoin,
        standby=standby,
        inject=net.inject,
        inject_seed=net.inject_seed,
        lookahead=net.lookahead,
        actuator=net.actuator,
        slot_policy=net.slot_policy,
        halt_after=halt_after,
    )
    run_node(opts)
