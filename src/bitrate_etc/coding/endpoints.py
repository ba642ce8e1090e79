"""The encoder (Algorithm 1) and the decoder (Algorithm 2).

They share only what the paper lets them share: the plant matrices, ν, the channel's
Δ(·), the quantizer, and the initial x̂(t0), d_e(t0), t0 (:class:`SharedKnowledge`).
The decoder receives packets as ``bytes`` and never reads the plant state.

Both keep (x̂(r_k), r_k) and (δ_k, t_k), from which, for t ∈ [r_k, r_{k+1}),

* x̂(t) = e^{Ā(t − r_k)} x̂(r_k)                                   (4a)
* d_e(t) = ‖e^{A(t − t_k)}‖∞ δ_k + ν/‖A‖ (e^{‖A‖(t − t_k)} − 1)   (26a)
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from .._linalg import FloatArray, inf_norm, small_expm
from ..channel import Channel
from .quantizer import HypercubeQuantizer, Quantizer
from .wire import Packet

if TYPE_CHECKING:
    from ..design import Design

__all__ = ["Decoder", "Encoder", "SharedKnowledge", "endpoints"]


@dataclass(frozen=True, eq=False)
class SharedKnowledge:
    """What encoder and decoder both know before the zoom-in stage starts."""

    A: FloatArray
    Abar: FloatArray
    nu: float
    t0: float
    xhat0: FloatArray
    de0: float
    channel: Channel
    quantizer: Quantizer

    @classmethod
    def from_design(cls, design: Design, *, nu: float | None = None) -> SharedKnowledge:
        """What both ends of ``design``'s loop know (ν: the design's unless given)."""
        return cls(
            A=design.A,
            Abar=design.Abar,
            nu=design.nu if nu is None else nu,
            t0=design.t0,
            xhat0=design.xhat0.copy(),
            de0=design.de0,
            channel=design.channel,
            quantizer=HypercubeQuantizer(),
        )

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def normA(self) -> float:
        return float(np.linalg.norm(self.A, 2))


_EXPS: weakref.WeakKeyDictionary[
    SharedKnowledge, tuple[Callable[[float], FloatArray], Callable[[float], FloatArray]]
] = weakref.WeakKeyDictionary()


def _exponentials(
    shared: SharedKnowledge,
) -> tuple[Callable[[float], FloatArray], Callable[[float], FloatArray]]:
    """τ ↦ e^{Aτ} and τ ↦ e^{Āτ}, memoized per shared knowledge: both ends compute the same
    pure function of what they share, so the encoder and the decoder of one loop can share
    the memo (the same numbers, computed once)."""
    hit = _EXPS.get(shared)
    if hit is None:
        eA = lru_cache(maxsize=256)(small_expm(shared.A))
        eAbar = lru_cache(maxsize=256)(small_expm(shared.Abar))

        hit = _EXPS[shared] = (eA, eAbar)
    return hit


class _Endpoint:
    """State and flow common to both ends: (x̂(r), r) and (δ, t_ref)."""

    def __init__(self, shared: SharedKnowledge) -> None:
        self.shared = shared
        self.k = 0
        self.r = shared.t0
        self.xhat_r = np.array(shared.xhat0, dtype=float)
        self.t_ref = shared.t0
        self.delta = float(shared.de0)
        self._normA = shared.normA
        self._eA, self._eAbar = _exponentials(shared)

    def xhat(self, t: float) -> FloatArray:
        """x̂(t) for t ≥ r_k, eq. (4a)."""
        return self._eAbar(t - self.r) @ self.xhat_r

    def de(self, t: float) -> float:
        """d_e(t) for t ≥ r_k, eq. (26a) (= (12a) when communication is instantaneous)."""
        tau = t - self.t_ref
        grow = 0.0
        if self.shared.nu:
            grow = self.shared.nu * (math.expm1(self._normA * tau) / self._normA)
        return inf_norm(self._eA(tau)) * self.delta + grow

    def _update(
        self, z_k: FloatArray, z_D: FloatArray, delta_k: float, t_k: float, r_k: float
    ) -> None:
        """Steps 6 and 7 of Algorithms 1 and 2."""
        dk = r_k - t_k
        if dk == 0.0:
            self.xhat_r = z_D
        else:
            self.xhat_r = self._eAbar(dk) @ z_k + self._eA(dk) @ (z_D - z_k)
        self.r = r_k
        self.t_ref = t_k
        self.delta = delta_k
        self.k += 1


class Encoder(_Endpoint):
    """The sensor side (Algorithm 1). It reads x(t_k) and emits packets as bytes."""

    def __init__(self, shared: SharedKnowledge) -> None:
        super().__init__(shared)
        self._pending: tuple[Packet, FloatArray, float, float, float] | None = None
        #: coordinates that fell outside the box at encoding (should never happen)
        self.out_of_box: list[tuple[int, float]] = []
        #: the encoding error just after the last packet's centroid, x(t_k) − z_D,k
        self.residual: FloatArray = np.zeros(shared.n)

    @property
    def busy(self) -> bool:
        """A packet was sent and not yet delivered (Theorem V.4 waits for r_k)."""
        return self._pending is not None

    def encode(self, error: FloatArray, t_k: float, p: int) -> bytes:
        """Steps 2-4: store z_k = x̂(t_k^-), quantize x(t_k) with p bits per coordinate.

        The sensor measures the encoding error ``error`` = x(t_k) − x̂(t_k^-) (the plant
        state relative to the controller's state, which both ends know); a simulation
        knows it as its own state coordinate, to its own relative precision. The error
        left after the centroid, x_e(t_k), is :attr:`residual`.
        """
        if self._pending is not None:
            raise RuntimeError("the encoder is still waiting for the previous delivery")
        z_k = self.xhat(t_k)
        half = self.de(t_k)  # d_e(t_k^-)
        q = self.shared.quantizer
        idx, self.residual = q.encode(error, half, p)
        excess = inf_norm(np.asarray(error)) - half
        # the paper's d_e(t0) = 2 ||x(t0) - xhat(t0)||, and the same tie for n = 1, put a
        # coordinate on the box's edge: an ulp outside by rounding is not a violation
        if excess > 1e-12 * half:
            self.out_of_box.append((self.k + 1, excess))
        packet = Packet(p=p, indices=tuple(idx))
        self._pending = (packet, z_k, half, q.cell_half_width(half, p), t_k)
        return packet.to_bytes()

    def deliver(self, r_k: float) -> None:
        """Steps 5-7 at the reception time r_k."""
        if self._pending is None:
            raise RuntimeError("nothing to deliver")
        packet, z_k, half, delta_k, t_k = self._pending
        z_D = self.shared.quantizer.decode(list(packet.indices), z_k, half, packet.p)
        self._update(z_k, z_D, delta_k, t_k, r_k)
        self._pending = None


class Decoder(_Endpoint):
    """The controller side (Algorithm 2): bytes in, x̂ out. It never sees x."""

    def __init__(self, shared: SharedKnowledge) -> None:
        super().__init__(shared)
        self.received: list[bytes] = []

    def receive(self, data: bytes, r_k: float) -> FloatArray:
        """Steps 2-7 at r_k; returns x̂(r_k)."""
        packet = Packet.from_bytes(bytes(data), self.shared.n)
        p = packet.p
        dk = self.shared.channel.delay(p)  # common knowledge of the communication time
        t_k = r_k - dk
        # step 2: z_k = e^{-Ā Δ_k} x̂(r_k^-) = x̂(t_k^-), the flow of (4a) from (x̂(r_{k-1}),
        # r_{k-1}) to t_k ≥ r_{k-1}: the encoder's own computation, not a backward one
        z_k = self.xhat(t_k)
        de_minus = self.de(t_k)  # the parenthesis of step 4: d_e(t_k^-)
        delta_k = self.shared.quantizer.cell_half_width(de_minus, p)  # step 4 (guarded)
        z_D = self.shared.quantizer.decode(list(packet.indices), z_k, de_minus, p)  # step 5
        self._update(z_k, z_D, delta_k, t_k, r_k)  # steps 6, 7
        self.received.append(bytes(data))
        return self.xhat_r.copy()


def endpoints(design: Design, *, nu: float | None = None) -> tuple[Any, Any]:
    """A fresh (encoder, decoder) pair for ``design``: the paper's, or its coding scheme's
    (``design.coding``, e.g. the modal quantizer)."""
    shared = SharedKnowledge.from_design(design, nu=nu)
    if design.coding is None:
        return Encoder(shared), Decoder(shared)
    from .modal import ModalDecoder, ModalEncoder

    return ModalEncoder(shared, design.coding), ModalDecoder(shared, design.coding)
