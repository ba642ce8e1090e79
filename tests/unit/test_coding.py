"""The quantizer (13), the wire format, and the encoder/decoder pair (Algorithms 1, 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bitrate_etc.channel import ConstantDelay, Instantaneous
from bitrate_etc.coding import (
    Decoder,
    Encoder,
    HypercubeScheme,
    Packet,
    SharedKnowledge,
    pack_fields,
    unpack_fields,
)
from bitrate_etc.coding.quantizer import GUARD, cell, guarded, post_bound


class _Q:
    """The hypercube scheme's cells at any dimension (its n only shapes the packets)."""

    def encode(self, error: np.ndarray, d: float, p: int) -> tuple[list[int], np.ndarray]:
        enc = HypercubeScheme(np.zeros((len(error), len(error))), 0.0).encode(
            error, d, (p,) * len(error)
        )
        return list(enc.indices), enc.residual

    def decode(self, idx: list[int], c: np.ndarray, d: float, p: int) -> np.ndarray:
        return HypercubeScheme(np.zeros((len(c), len(c))), 0.0).decode(idx, c, d, (p,) * len(c))


Q = _Q()


def _cells(error: list[float], d: float, p: int) -> list[int]:
    return Q.encode(np.array(error), d, p)[0]


def test_cells_and_centroids() -> None:
    """The tie rule of (13) on the cells themselves: 4 cells of width 0.5 on [-1, 1]."""
    assert [cell(e, 1.0, 2)[0] for e in (-1.0, -0.75, -0.5, 0.0, 0.999, 1.0)] == [
        0,  # lower edge: bottom cell
        0,
        1,  # interior boundary: upper cell
        2,
        3,
        3,  # upper edge: top cell
    ]
    assert cell(-0.5, 1.0, 2) == (1, -0.25)


def test_the_scheme_cuts_the_guarded_box() -> None:
    """Encoder and decoder cut [-(1 + GUARD) d, (1 + GUARD) d]: centroids at
    ±(1 + GUARD) d (2i + 1 − 2^p) / 2^p, and the error left is at most δ_k = post_bound."""
    c, d, p = np.array([0.0]), 1.0, 2
    w = guarded(d)
    assert w == 1.0 + GUARD
    assert _cells([-1.0], d, p) == [0] and _cells([1.0], d, p) == [3]
    assert _cells([-0.5], d, p) == [1] and _cells([-0.5 * w], d, p) == [1]
    np.testing.assert_array_equal(Q.decode([0], c, d, p), [-0.75 * w])
    np.testing.assert_array_equal(Q.decode([3], c, d, p), [0.75 * w])
    assert post_bound(d, p) == 0.25 * w


def test_outside_the_box_is_clipped() -> None:
    assert _cells([5.0, -5.0], 1.0, 3) == [7, 0]


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 6), st.integers(1, 30), st.floats(1e-6, 1e6), st.integers(0, 2**32 - 1))
def test_quantization_error_is_half_a_cell(n: int, p: int, d: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    c = rng.normal(size=n) * d
    e = rng.uniform(-d, d, size=n)
    idx, res = Q.encode(e, d, p)
    assert all(0 <= i < 2**p for i in idx)
    xq = Q.decode(idx, c, d, p)
    slack = 8 * np.finfo(float).eps * (np.max(np.abs(c)) + d)
    assert np.max(np.abs(c + e - xq)) <= post_bound(d, p) + slack
    # the residual is exact to its own rounding: no slack at all against δ_k
    assert np.max(np.abs(res)) <= post_bound(d, p)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 200), st.floats(1e-300, 1e300), st.floats(-1.0, 1.0))
def test_cells_are_exact_for_any_p(p: int, d: float, frac: float) -> None:
    """Any p up to the header's 255 bits: the residual e − centroid is exact (one rounding),
    within δ_k, and the index is the one exact arithmetic gives."""
    e = frac * d
    (i,), (r,) = Q.encode(np.array([e]), d, p)
    assert 0 <= i < 2**p
    assert abs(r) <= post_bound(d, p)
    from fractions import Fraction

    exact = Fraction(e) - Fraction(guarded(d)) * (2 * i + 1 - 2**p) / 2**p
    assert r == float(exact)


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 255), st.floats(1e-200, 1e200), st.integers(-4096, 4096))
def test_an_error_ulps_outside_its_bound_stays_within_delta(p: int, d: float, ulps: int) -> None:
    """Where (12) is attained (n = 1, a constant disturbance along the worst direction) the
    flow's x_e and the bound d_e are two roundings of one number: x_e may exceed d_e by a
    few ulps. The guarded box contains it for any p, so the residual is within δ_k; with
    cells of [-d_e, d_e] it was half a cell plus the excess, over δ_k from p ≈ 20 (the
    campaign plant of examples/reliability/edge-constant-1state.toml)."""
    e = d * (1.0 + ulps * 2.0**-52)
    for x in (e, -e):
        (_,), (r,) = Q.encode(np.array([x]), d, p)
        assert abs(r) <= post_bound(d, p)


@pytest.mark.parametrize("widths", [[1], [3, 3], [7, 7, 7], [12, 12], [13] * 5, [52, 52]])
def test_pack_unpack_round_trip(widths: list[int]) -> None:
    rng = np.random.default_rng(sum(widths))
    vals = [int(rng.integers(0, 2**w)) for w in widths]
    data = pack_fields(vals, widths)
    assert len(data) == math.ceil(sum(widths) / 8)
    assert unpack_fields(data, widths) == vals


def test_wire_layout_msb_first_zero_padding() -> None:
    # n = 3 fields of p = 3 bits: 101 011 111 -> 10101111 1(0000000); n p = 9, not a multiple of 8
    assert pack_fields([5, 3, 7], [3, 3, 3]) == bytes([0b10101111, 0b10000000])
    with pytest.raises(ValueError, match="padding"):
        unpack_fields(bytes([0b10101111, 0b10000001]), [3, 3, 3])
    with pytest.raises(ValueError, match="does not fit"):
        pack_fields([8], [3])


def test_packet_header_carries_p() -> None:
    pk = Packet(p=12, indices=(0xBCF, 0x573))
    data = pk.to_bytes()
    assert data == bytes([12]) + bytes.fromhex("bcf573")
    assert Packet.from_bytes(data, 2) == pk
    assert pk.payload_bits == 24
    with pytest.raises(ValueError, match="bad header"):
        Packet.from_bytes(bytes([0, 1, 2]), 2)
    big = Packet(p=200, indices=(2**199 + 5, 3))  # p > 52: the header's byte carries it
    assert Packet.from_bytes(big.to_bytes(), 2) == big


def test_paper_first_packet_decodes_to_the_recorded_centroid(scenario_results) -> None:  # type: ignore[no-untyped-def]
    """The payload in result.json is the real one: decoding it gives the controller's x̂."""
    r = scenario_results["inst-p12"]
    tx = r.transmissions[0]
    pk = Packet.from_bytes(bytes.fromhex(tx.packet), 2)
    xq = Q.decode(list(pk.indices), r.design.xhat0, tx.de_minus, tx.p)  # x̂(t1^-) = 0 (u = 0)
    post = next(i for i, ph in enumerate(r.trajectory.phase) if ph == "post")
    # the trajectory's x̂ is x − x_e (the flow carries x and x_e): the same to rounding of x
    scale = max(1.0, float(np.max(np.abs(r.trajectory.x[post]))))
    np.testing.assert_allclose(xq, r.trajectory.xhat[post], rtol=0, atol=1e-14 * scale)


def _shared(delay: float) -> SharedKnowledge:
    A = np.array([[1.0, -2.0], [1.0, 4.0]])
    Abar = A + np.array([[0.0], [1.0]]) @ np.array([[2.0, -8.0]])
    ch = Instantaneous() if delay == 0 else ConstantDelay(delay)
    return SharedKnowledge(
        A=A,
        Abar=Abar,
        t0=0.0,
        xhat0=np.zeros(2),
        de0=12.0,
        channel=ch,
        scheme=HypercubeScheme(A, 0.01),
    )


@pytest.mark.parametrize("delay", [0.0, 1.1e-3, 0.05])
def test_decoder_follows_encoder_from_bytes_only(delay: float) -> None:
    """Lemma V.1: Algorithms 1 and 2 keep x̂ and d_e identical at every r_k."""
    enc, dec = Encoder(_shared(delay)), Decoder(_shared(delay))
    rng = np.random.default_rng(0)
    t = 0.0
    for k in range(1, 12):
        t += float(rng.uniform(0.2, 1.0))
        data = enc.encode(rng.uniform(-1, 1, 2) * enc.de(t), t, (int(rng.integers(3, 16)),) * 2)
        r = t + delay
        xd = dec.receive(data, r)
        enc.deliver(r)
        np.testing.assert_allclose(xd, enc.xhat_r, rtol=1e-12, atol=1e-12)
        assert dec.de(r + 0.3) == pytest.approx(enc.de(r + 0.3), rel=1e-12)
        assert dec.k == enc.k == k
        t = r


def test_encoder_refuses_a_second_packet_in_flight() -> None:
    enc = Encoder(_shared(0.01))
    enc.encode(np.array([1.0, 1.0]), 0.1, (4, 4))
    with pytest.raises(RuntimeError, match="waiting"):
        enc.encode(np.array([1.0, 1.0]), 0.105, (4, 4))


def test_an_abandoned_packet_leaves_the_encoder_as_it_was() -> None:
    enc = Encoder(_shared(0.01))
    before = (enc.k, enc.delta, enc.t_ref, enc.xhat_r.copy())
    enc.encode(np.array([1.0, 1.0]), 0.1, (4, 4))
    enc.abandon()
    assert not enc.busy
    assert (enc.k, enc.delta, enc.t_ref) == before[:3]
    np.testing.assert_array_equal(enc.xhat_r, before[3])
    with pytest.raises(RuntimeError, match="nothing in flight"):
        enc.abandon()
