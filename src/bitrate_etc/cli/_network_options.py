"""The options of a networked loop, declared once for ``bitrate-etc network`` (the four
processes on localhost) and ``bitrate-etc node`` (one of them).

:func:`net_options` adds them to a command, which receives them as one
:class:`NetOptions`. A help names the process an option concerns (``Channel:``,
``Wall clock, sensor:``) where that is one of several.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import typer

if TYPE_CHECKING:
    from ..network.emulator import Faults

#: the five fault options, in the order of :func:`faults`'s arguments
_FAULTS = ("loss", "duplication", "reorder", "reorder_delay", "bit_flips")


def _declarations(seed_flag: str) -> list[tuple[str, type, Any]]:
    """(parameter, type, typer option) of every option, in the order ``--help`` lists them."""
    return [
        ("clock", str, typer.Option("virtual", "--clock", help="virtual (deterministic) or wall.")),
        ("speed", float, typer.Option(1.0, "--speed", help="Wall clock: simulated s per real s.")),
        (
            "key_file",
            str,
            typer.Option(
                None,
                "--key-file",
                help="Pre-shared frame key (sensor, controller): authenticated frames.",
            ),
        ),
        (
            "horizon",
            float,
            typer.Option(None, "--horizon", help="Override simulation.horizon (s)."),
        ),
        ("loss", float, typer.Option(0.0, "--loss", help="Channel: loss probability per frame.")),
        (
            "duplication",
            float,
            typer.Option(0.0, "--duplication", help="Channel: duplication probability."),
        ),
        ("reorder", float, typer.Option(0.0, "--reorder", help="Channel: reordering probability.")),
        (
            "reorder_delay",
            float,
            typer.Option(0.0, "--reorder-delay", help="Channel: max extra delay (s)."),
        ),
        (
            "bit_flips",
            float,
            typer.Option(0.0, "--bit-flips", help="Channel: bit-flip probability per bit."),
        ),
        ("channel_seed", int, typer.Option(0, seed_flag, help="Channel: the faults' seed.")),
        (
            "inject",
            int,
            typer.Option(
                0,
                "--inject",
                help="A fifth process, the injector, sends this many forged and as many "
                "replayed frames.",
            ),
        ),
        ("inject_seed", int, typer.Option(0, "--inject-seed", help="The injector's seed.")),
        (
            "lookahead",
            float,
            typer.Option(
                None,
                "--lookahead",
                help="Wall clock, sensor: the lateness budget L (simulated s) the sampled "
                "sensor certifies beyond the next sample (default: 4 ms real times the speed, "
                "about the 95th percentile measured; 0 for a delayed design on the honest "
                "actuator, whose T_M is the budget) (docs/network.md).",
            ),
        ),
        (
            "actuator",
            str,
            typer.Option(
                "arrival",
                "--actuator",
                help="Wall clock: the plant applies each x̂ at its real arrival (arrival, the "
                "honest trajectory; a delayed design is decoded at a slot after the arrival and "
                "the guarantee holds when every a_k - t_k <= T_M) or at its model reception "
                "time r_k (model).",
            ),
        ),
        (
            "slot_policy",
            str,
            typer.Option(
                "latest",
                "--slot-policy",
                help="Wall clock, delayed design, honest actuator: the controller decodes each "
                "frame at the latest slot r <= t_k + T_M still ahead of it (latest, a playout "
                "buffer: the most time for the update to reach the plant) or at the first slot "
                "after it (earliest).",
            ),
        ),
    ]


@dataclass(frozen=True)
class NetOptions:
    """The options of a networked loop, as a command receives them.

    Attributes
    ----------
    clock : str
        ``"virtual"`` (deterministic) or ``"wall"``.
    speed : float
        Wall clock: simulated seconds per real second.
    key_file : str or None
        The pre-shared frame key's file (``None``: unauthenticated frames).
    horizon : float or None
        Overrides ``simulation.horizon`` (s).
    faults : Faults
        The channel's faults (``--loss``, ``--duplication``, ``--reorder``,
        ``--reorder-delay``, ``--bit-flips``).
    channel_seed : int
        The faults' seed.
    inject, inject_seed : int
        The injector's count of forged (and of replayed) frames, and its seed.
    lookahead : float or None
        Wall clock: the sampled sensor's lateness budget L (simulated s; ``None``: the
        default of :func:`bitrate_etc.network.node.lookahead_of`).
    actuator, slot_policy : str
        Wall clock: when the plant applies x̂ (``"arrival"`` or ``"model"``), and the slot
        a delayed design's frame is decoded at (``"latest"`` or ``"earliest"``).
    """

    clock: str
    speed: float
    key_file: str | None
    horizon: float | None
    faults: Faults
    channel_seed: int
    inject: int
    inject_seed: int
    lookahead: float | None
    actuator: str
    slot_policy: str


def faults(
    loss: float, duplication: float, reorder: float, reorder_delay: float, bit_flips: float
) -> Faults:
    """The channel's faults of the five fault options."""
    from ..network.emulator import Faults

    return Faults(
        loss=loss,
        duplication=duplication,
        reorder=reorder,
        reorder_delay=reorder_delay,
        bit_flip_rate=bit_flips,
    )


def net_options(seed_flag: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """Give a command the options of a networked loop.

    Parameters
    ----------
    seed_flag : str
        The flag of the faults' seed: ``"--seed"`` for ``network``, ``"--channel-seed"``
        for ``node`` (whose ``--seed`` is the disturbance's).

    Returns
    -------
    callable
        A decorator (under ``@app.command``) of a command with a keyword-only parameter
        ``net: NetOptions``: typer sees the options in its place, the command gets them
        as one :class:`NetOptions`.
    """
    declared = _declarations(seed_flag)
    names = [name for name, _, _ in declared]

    def decorate(command: Callable[..., None]) -> Callable[..., None]:
        own = inspect.signature(command, eval_str=True)
        params: list[inspect.Parameter] = []
        for p in own.parameters.values():
            if p.name != "net":
                params.append(p)
                continue
            params += [
                inspect.Parameter(n, p.kind, default=o, annotation=t) for n, t, o in declared
            ]

        def run(**kwargs: Any) -> None:
            given = {n: kwargs.pop(n) for n in names}
            fault = faults(*(given.pop(n) for n in _FAULTS))
            command(**kwargs, net=NetOptions(faults=fault, **given))

        run.__name__, run.__doc__ = command.__name__, command.__doc__
        run.__signature__ = own.replace(parameters=params)  # type: ignore[attr-defined]
        run.__annotations__ = {p.name: p.annotation for p in params}
        return run

    return decorate
