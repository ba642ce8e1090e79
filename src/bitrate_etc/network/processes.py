"""The entry point of one process of a networked loop (``bitrate-etc node ROLE ...``).

:func:`run_node` loads the experiment (every process: the shared knowledge), warms the code
paths of a frame up before t0 on the wall clock (:func:`warm_up`), binds its endpoint as a
:class:`~bitrate_etc.network.node.Node` and runs its role's main (:mod:`.roles`) for the
clock and the protocol of the run; the wall-clock processes keep awake meanwhile.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

from ..coding.base import NoAllocation
from .errors import NetworkUsageError
from .frame import Frame, encode_frame
from .link import Link
from .node import Node, NodeOptions, check_sampled_recovery, sensor_period_of, slot_protocol
from .nodes import ControllerNode, SensorNode
from .roles.channel import run_channel
from .roles.controller import run_controller
from .roles.injector import run_injector
from .roles.plant import run_plant
from .roles.sensor import run_sensor
from .runtime import PlantCore, RunSpec, from_plain, prepare, to_plain
from .udp import open_endpoint

__all__ = ["run_node", "warm_up"]


_ROLE_MAIN = {
    "plant": run_plant,
    "sensor": run_sensor,
    "controller": run_controller,
    "channel": run_channel,
    "injector": run_injector,
}


#: real seconds between the wake-ups of a wall-clock process's keep-awake task
KEEP_AWAKE = 1e-3


async def _keep_awake() -> None:
    """Wake the process every :data:`KEEP_AWAKE` s. Measured in one run each (inst-p12,
    S = 8): without it every hop of the first frame, after seconds of idling, took about
    3 ms real and its update reached the plant 94 ms (simulated) late; with it, 32 ms."""
    while True:
        await asyncio.sleep(KEEP_AWAKE)


def warm_up(spec: RunSpec) -> None:
    """One transmission of the run's loop in this process, thrown away: the code paths of
    a frame (the detector, the encoder, the decoder, the plant's jump, the messages) run
    once before t0, so that the first frame of a wall-clock run does not pay for their
    first calls."""
    plant = PlantCore(spec)
    sensor = SensorNode(spec.design, bits=spec.bits)
    controller = ControllerNode(spec.design)
    enc = sensor.encoder
    got = plant.predict(enc.delta, enc.t_ref)
    if got is None:
        return
    t = max(spec.design.t0, got[0] - sensor_period_of(spec))
    ev = plant.sample(t, got[1])
    here = ("127.0.0.1", 0)
    wire = Link("plant", {}, b"warm-up", None).seal(
        "sensor", "event", to_plain({"t": ev.t, "x": ev.x, "xe": ev.xe})
    )
    from_plain(Link("sensor", {"plant": here}, b"warm-up", None).open(wire, here))
    try:
        _k, packet = sensor.transmit_packet(ev.t, ev.xe, ev.V, ev.Vd, ev.reason)
    except NoAllocation:
        return
    r = sensor.transmissions[-1].r
    if r is None:
        return
    xhat = controller.receive_packet(packet, r)
    plant.update(r, xhat, packet, arrival=r + sensor_period_of(spec))
    encode_frame(Frame.data(1, packet))
    plant.predict(enc.delta, enc.t_ref)


async def _main(opts: NodeOptions) -> None:
    status: dict[str, Any] = {"role": opts.role, "status": "starting", "started": time.time()}
    loop = asyncio.get_running_loop()
    # the launcher's SIGTERM (another process failed) cancels whatever runs, from the first
    # instant (a warm-up in progress: at its end); the role writes what it has, and the
    # status says so
    running: list[asyncio.Task[Any]] = []
    me = asyncio.current_task()
    assert me is not None
    loop.add_signal_handler(signal.SIGTERM, lambda: (running[-1] if running else me).cancel())
    nodes: list[Node] = []
    try:
        await _run(opts, running, nodes)
        status["status"] = "finished"
    except asyncio.CancelledError:
        status |= {"status": "aborted", "error": "stopped by SIGTERM (the launcher)"}
        raise NetworkUsageError(
            f"the {opts.role} was stopped (SIGTERM) before its run ended", parameter="network"
        ) from None
    except BaseException as exc:
        status |= {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        raise
    finally:
        status["ended"] = time.time()
        if nodes:
            status["link"] = nodes[0].link_report()
        _write_status(opts, status)


async def _run(opts: NodeOptions, running: list[asyncio.Task[Any]], nodes: list[Node]) -> None:
    """Load, warm up, bind, wait for the start, run the role's main (``running``: its task,
    for the SIGTERM handler; ``nodes``: the node, for the status)."""
    tag_bits = opts.key.tag_bits if opts.key is not None else opts.tag_bits
    spec = prepare(opts.experiment, seed=opts.seed, horizon=opts.horizon, tag_bits=tag_bits)
    check_sampled_recovery(spec, opts.clock, opts.recovery)
    if opts.clock == "wall" and opts.role in ("plant", "sensor", "controller", "channel"):
        warm_up(spec)
    if opts.standby:  # imported and warmed up: take over when told (the port is free then)
        print("ready", flush=True)
        line = (await asyncio.to_thread(sys.stdin.readline)).split()
        if not line or line[0] != "go":
            return
        if len(line) > 1:  # the epoch of the run's t0, known once the run started
            opts = dataclasses.replace(opts, epoch=float(line[1]))
    ep = await open_endpoint(opts.listen[0], opts.listen[1])
    node = Node(opts, spec, ep)
    nodes.append(node)
    pump = asyncio.create_task(node.pump())
    awake = asyncio.create_task(_keep_awake()) if opts.clock == "wall" else None
    try:
        await node.wait_start()
        wall_recovery = opts.recovery and opts.clock == "wall"
        if (
            wall_recovery
            and opts.role in ("sensor", "controller")
            and not slot_protocol(opts, spec)
        ):
            raise NetworkUsageError(
                "the recovery protocol on the wall clock needs the slot protocol (a "
                "delayed design, --actuator arrival)",
                parameter="--recovery",
            )
        task = asyncio.create_task(_ROLE_MAIN[opts.role](node))
        running.append(task)
        await task
    finally:
        node.done = True
        pump.cancel()
        if awake is not None:
            awake.cancel()
        ep.close()


def _write_status(opts: NodeOptions, status: dict[str, Any]) -> None:
    """``REPORT.status``: how the process ended (finished, failed with its error, aborted),
    when (real s), and its link's counts; the launcher names the process that failed first
    by it."""
    if opts.report is None:
        return
    path = Path(opts.report + ".status")
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text(json.dumps(status, allow_nan=True), encoding="utf-8")
    tmp.replace(path)


def run_node(opts: NodeOptions) -> None:
    """Run one process of a networked loop until the sensor ends the run.

    The process uses one BLAS thread (threadpoolctl): the plant's matrix exponentials are
    of a few rows, and OpenBLAS waking its thread pool for each took 8-16 ms real on two
    cores (0.03 ms on one thread), the largest term of a frame's lateness."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        asyncio.run(_main(opts))
