"""The encoder (Algorithm 1) and the decoder (Algorithm 2), for any coding scheme.

They share only what the paper lets them share: the plant matrices, the channel's Δ(·),
the coding scheme (built from A and ν), and the initial x̂(t0), d_e(t0), t0
(:class:`SharedKnowledge`). The decoder receives packets as ``bytes`` and never reads
the plant state.

Both keep (x̂(r_k), r_k) and (δ_k, t_k), from which, for t ∈ [r_k, r_{k+1}),

* x̂(t) = e^{Ā(t − r_k)} x̂(r_k)                                   (4a)
* the quantization box at t, the scheme's :meth:`~bitrate_etc.coding.base.CodingScheme.box`
  of e^{A(t − t_k)} and δ_k (for the hypercube, d_e(t) of (26a)).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._linalg import FloatArray, factorization
from ..channel import Channel
from .base import CodingScheme

if TYPE_CHECKING:
    from ..design import Design

__all__ = ["Decoder", "Encoder", "SharedKnowledge", "endpoints"]


@dataclass(frozen=True, eq=False)
class SharedKnowledge:
    """What encoder and decoder both know before the zoom-in stage starts."""

    A: FloatArray
    Abar: FloatArray
    t0: float
    xhat0: FloatArray
    de0: float
    channel: Channel
    scheme: CodingScheme

    @classmethod
    def from_design(cls, design: Design) -> SharedKnowledge:
        """What both ends of ``design``'s loop know."""
        return cls(
            A=design.A,
            Abar=design.Abar,
            t0=design.t0,
            xhat0=design.xhat0.copy(),
            de0=design.de0,
            channel=design.channel,
            scheme=design.coding,
        )

    @property
    def n(self) -> int:
        return int(self.A.shape[0])


def _exponentials(
    shared: SharedKnowledge,
) -> tuple[Callable[[float], FloatArray], Callable[[float], FloatArray]]:
    """τ ↦ e^{Aτ} and τ ↦ e^{Āτ} from the factorizations of A and Ā
    (:func:`bitrate_etc._linalg.factorization`): both ends compute the same pure function
    of what they share, so the encoder and the decoder of one loop share the memo."""
    return factorization(shared.A).expm, factorization(shared.Abar).expm


class _Endpoint:
    """State and flow common to both ends: (x̂(r), r) and (δ, t_ref)."""

    def __init__(self, shared: SharedKnowledge) -> None:
        self.shared = shared
        self.scheme = shared.scheme
        self.k = 0
        self.r = shared.t0
        self.xhat_r = np.array(shared.xhat0, dtype=float)
        self.t_ref = shared.t0
        self.delta: Any = self.scheme.initial(shared.de0)
        self._eA, self._eAbar = _exponentials(shared)
        #: the last box computed: (τ, the δ it was computed from, the box); the box is a
        #: pure function of (τ, δ), so it is valid while δ is the same object
        self._last_box: tuple[float, Any, Any] | None = None

    def xhat(self, t: float) -> FloatArray:
        """x̂(t) for t ≥ r_k, eq. (4a)."""
        return self._eAbar(t - self.r) @ self.xhat_r

    def box(self, t: float) -> Any:
        """The quantization box at t ≥ r_k (the hypercube: d_e(t) of (26a), = (12a) when
        communication is instantaneous)."""
        tau = t - self.t_ref
        last = self._last_box
        if last is not None and last[0] == tau and last[1] is self.delta:
            return last[2]  # the sensor asks at t_k for ε, the bits and the encoding
        box = self.scheme.box(self._eA(tau), self.delta, tau)
        if isinstance(box, np.ndarray):
            box.setflags(write=False)  # shared by the callers at t
        self._last_box = (tau, self.delta, box)
        return box

    def de(self, t: float) -> float:
        """The ε-numerator N(t) of the box at t (the hypercube: d_e(t))."""
        return self.scheme.numerator(self.box(t))

    def _update(
        self, z_k: FloatArray, z_D: FloatArray, delta_k: Any, t_k: float, r_k: float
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
        self._pending: tuple[tuple[int, ...], tuple[int, ...], FloatArray, Any, float] | None = None
        #: transmissions whose error fell outside the box at encoding (should never happen)
        self.out_of_box: list[tuple[int, float]] = []
        #: the encoding error just after the last packet's centroid, x(t_k) − z_D,k
        self.residual: FloatArray = np.zeros(shared.n)

    @property
    def busy(self) -> bool:
        """A packet was sent and not yet delivered (Theorem V.4 waits for r_k)."""
        return self._pending is not None

    def encode(self, error: FloatArray, t_k: float, alloc: Sequence[int]) -> bytes:
        """Steps 2-4: store z_k = x̂(t_k^-), quantize the error with ``alloc``.

        The sensor measures the encoding error ``error`` = x(t_k) − x̂(t_k^-) (the plant
        state relative to the controller's state, which both ends know); a simulation
        knows it as its own state coordinate, to its own relative precision. The error
        left after the centroid, x_e(t_k), is :attr:`residual`.
        """
        if self._pending is not None:
            raise RuntimeError("the encoder is still waiting for the previous delivery")
        z_k = self.xhat(t_k)
        box = self.box(t_k)  # at t_k^-
        enc = self.scheme.encode(error, box, alloc)
        self.residual = enc.residual
        if enc.excess is not None:
            self.out_of_box.append((self.k + 1, enc.excess))
        alloc = tuple(int(p) for p in alloc)
        self._pending = (alloc, enc.indices, z_k, box, t_k)
        return self.scheme.pack(alloc, enc.indices)

    def abandon(self) -> None:
        """Forget the packet in flight without applying it (the decoder never got it): the
        encoder's state stays that of the last delivered packet."""
        if self._pending is None:
            raise RuntimeError("nothing in flight to abandon")
        self._pending = None

    def deliver(self, r_k: float) -> None:
        """Steps 5-7 at the reception time r_k."""
        if self._pending is None:
            raise RuntimeError("nothing to deliver")
        alloc, indices, z_k, box, t_k = self._pending
        z_D = self.scheme.decode(indices, z_k, box, alloc)
        self._update(z_k, z_D, self.scheme.post(box, alloc), t_k, r_k)
        self._pending = None


class Decoder(_Endpoint):
    """The controller side (Algorithm 2): bytes in, x̂ out. It never sees x."""

    def __init__(self, shared: SharedKnowledge) -> None:
        super().__init__(shared)
        self.received: list[bytes] = []

    def receive(self, data: bytes, r_k: float) -> FloatArray:
        """Steps 2-7 at r_k; returns x̂(r_k)."""
        alloc, indices = self.scheme.unpack(bytes(data))
        # the communication time is common knowledge: Δ(p) of the packet's own bits
        t_k = r_k - self.shared.channel.delay(self.scheme.delay_argument(alloc))
        return self._receive(data, alloc, indices, t_k, r_k)

    def receive_at(self, data: bytes, t_k: float, r_k: float) -> FloatArray:
        """Steps 2-7 for a packet encoded at t_k and applied at r_k ≥ t_k, both given (a
        link whose delay is not Δ(p): the sender names t_k, the receiver the slot r_k);
        returns x̂(r_k). With r_k = t_k + Δ(p) this is :meth:`receive`."""
        if not r_k >= t_k:
            raise ValueError(
                f"r_k = {r_k!r} precedes t_k = {t_k!r}: a packet is applied after it is encoded"
            )
        alloc, indices = self.scheme.unpack(bytes(data))
        return self._receive(data, alloc, indices, t_k, r_k)

    def restore(self, xhat_r: FloatArray, r: float, delta: Any, t_ref: float) -> None:
        """Set the state (x̂(r), r) and (δ, t_ref) to another endpoint's (a resynchronisation)."""
        self.xhat_r = np.array(xhat_r, dtype=float)
        self.r, self.delta, self.t_ref = float(r), delta, float(t_ref)

    def _receive(
        self, data: bytes, alloc: Sequence[int], indices: Sequence[int], t_k: float, r_k: float
    ) -> FloatArray:
        # step 2: z_k = e^{-Ā Δ_k} x̂(r_k^-) = x̂(t_k^-), the flow of (4a) from (x̂(r_{k-1}),
        # r_{k-1}) to t_k ≥ r_{k-1}: the encoder's own computation, not a backward one
        z_k = self.xhat(t_k)
        box = self.box(t_k)  # the parenthesis of step 4: the box at t_k^-
        z_D = self.scheme.decode(indices, z_k, box, alloc)  # step 5
        self._update(z_k, z_D, self.scheme.post(box, alloc), t_k, r_k)  # steps 4, 6, 7
        self.received.append(bytes(data))
        return self.xhat_r.copy()


def endpoints(design: Design) -> tuple[Encoder, Decoder]:
    """A fresh (encoder, decoder) pair for ``design``'s loop and coding scheme."""
    shared = SharedKnowledge.from_design(design)
    return Encoder(shared), Decoder(shared)
