"""Invariants of simulated runs over random plants, initial states and all three triggers."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from strategies import designs

import bitrate_etc as be
from bitrate_etc.coding import Decoder, SharedKnowledge

SETTINGS = settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@SETTINGS
@given(designs(n_min=1, n_max=4))
def test_monitors_never_fire_and_decoder_replays(design: be.Design) -> None:
    """V ≤ V_d, ‖x_e‖∞ ≤ d_e, bits ≤ n p̄, sync; a fresh decoder fed only the packets
    reproduces the controller's x̂ at every r_k to 1e-9; inter-transmission times > 0.

    n = 1 included: there (12) is attained exactly, the hardest case for binary64, which
    the guarded box covers (coding.quantizer.GUARD, docs/numerics.md).
    """
    r = be.simulate(design, horizon=4.0, grid=200)
    assert r.success, r.message
    assert all(m.ok for m in r.monitors)
    if design.trigger != "finite":
        assert all(t.bits <= design.n * design.pbar for t in r.transmissions)
    # replay
    shared = SharedKnowledge.from_design(design)
    dec = Decoder(shared)
    posts = [i for i, ph in enumerate(r.trajectory.phase) if ph == "post"]
    received = [t for t in r.transmissions if t.r is not None]
    assert len(posts) == len(received) == len(r.received_packets)
    for tx, row in zip(received, posts, strict=True):
        xhat = dec.receive(bytes.fromhex(tx.packet), tx.r)
        scale = max(1.0, float(np.max(np.abs(xhat))))
        assert float(np.max(np.abs(xhat - r.trajectory.xhat[row]))) <= 1e-9 * scale
    ts = r.times()
    if ts.size > 1:
        assert float(np.min(np.diff(ts))) > 0
