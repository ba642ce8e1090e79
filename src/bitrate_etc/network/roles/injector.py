"""The injector process: a third party on the frame path (``--inject``).

It forges frames and replays frames it overheard (the channel's ``tap`` peer) to the
sensor's and the controller's ports, and logs each one it sent.
"""

from __future__ import annotations

import asyncio
import time
import zlib
from typing import Any

import numpy as np

from ..errors import NetworkUsageError
from ..frame import FrameKind
from ..node import IDLE_TIMEOUT, Node

__all__ = ["forge_frame", "run_injector"]


#: real seconds between two injected frames
INJECT_EVERY = 0.005


def forge_frame(rng: np.random.Generator, tag_bytes: int) -> tuple[str, bytes]:
    """A forged frame and its target: a DATA, RESYNC or ACK_AT frame with a random sequence
    number (0-63, where the run's are), a random payload and a random tag, and a valid CRC-32
    (anyone can compute one), so that only the tag tells it from a real one."""
    kind = [FrameKind.DATA, FrameKind.RESYNC, FrameKind.ACK_AT][int(rng.integers(3))]
    seq = int(rng.integers(64))
    body = bytes([1, int(kind) | (0x80 if tag_bytes else 0)]) + seq.to_bytes(4, "big")
    if kind is FrameKind.RESYNC:
        body += int(rng.integers(1 << 32)).to_bytes(4, "big")
    size = 2 if kind is FrameKind.ACK_AT else int(rng.integers(4, 80))
    body += rng.bytes(size) + rng.bytes(tag_bytes)
    target = "sensor" if kind is FrameKind.ACK_AT else "controller"
    return target, body + zlib.crc32(body).to_bytes(4, "big")


def _kind_of(data: bytes) -> FrameKind | int:
    """The kind code of a frame's bytes (a :class:`FrameKind`, or the unknown code)."""
    code = data[1] & 0x0F if len(data) > 1 else 0
    try:
        return FrameKind(code)
    except ValueError:
        return code


async def run_injector(node: Node) -> None:
    """A third process (seeded): ``inject`` forged frames and ``inject`` replays of frames it
    overheard (the channel copies what it delivers to the ``tap`` peer), sent to the
    controller's and the sensor's ports while the run goes on: ACK_AT, ACK and RESYNC_REQUEST
    frames to the sensor, DATA and RESYNC frames to the controller. Its report logs every
    frame sent (real time, target, forged or replayed, kind), so that the run can count
    those that reached a process after it ended or while it was down."""
    opts = node.opts
    rng = np.random.default_rng(opts.inject_seed)
    tag_bytes = 0 if opts.tag_bits == 0 else opts.tag_bits // 8
    heard: list[bytes] = []
    while not heard:  # the run has started when the first frame is overheard
        m = await node.get("raw", timeout=IDLE_TIMEOUT)
        if m["op"] != "raw":
            raise NetworkUsageError(
                f"the injector overheard nothing for {IDLE_TIMEOUT} s", parameter="--peer"
            )
        heard.append(bytes(m["data"]))
    sent = {"forged": 0, "replayed": 0}
    log: list[dict[str, Any]] = []
    to_sensor = (FrameKind.ACK_AT, FrameKind.ACK, FrameKind.RESYNC_REQUEST)
    for i in range(2 * opts.inject):
        await asyncio.sleep(INJECT_EVERY)
        while not node.inbox.empty():
            m = node.inbox.get_nowait()
            if m["op"] == "raw":
                heard.append(bytes(m["data"]))
        how = "forged" if i % 2 == 0 or not heard else "replayed"
        if how == "forged":
            target, data = forge_frame(rng, tag_bytes)
        else:
            data = heard[int(rng.integers(len(heard)))]
            target = "sensor" if _kind_of(data) in to_sensor else "controller"
        sent[how] += 1
        kind = _kind_of(data)
        name = kind.name if isinstance(kind, FrameKind) else str(kind)
        log.append({"real": time.time(), "target": target, "how": how, "kind": name})
        node.send_raw(target, data)
    node.write_report({"sent": sent, "heard": len(heard), "seed": opts.inject_seed, "log": log})
