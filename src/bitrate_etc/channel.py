"""Channel models Δ(t, p): the communication time of a packet of n·p bits (Section II).

* :class:`Instantaneous` — Δ ≡ 0 (Section IV);
* :class:`ConstantDelay` — Δ ≡ d (Section VI uses d = T_M);
* :class:`RateLimited` — Δ(t, p) = latency + n·p / rate_bps;
* :class:`UnknownDelay` — Δ_k ∈ [0, γ], unknown to both ends (the timing scheme's channel).

The first three are independent of t and known, which is what lets the decoder recover
t_k = r_k − Δ(p_k) (Section II: synchronized clocks, known communication time); the last
one is not, and only a scheme that needs no Δ(p) runs over it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "UNKNOWN_DELAYS",
    "Channel",
    "ConstantDelay",
    "Instantaneous",
    "RateLimited",
    "UnknownDelay",
    "clock_reading",
]


@dataclass(frozen=True)
class Channel:
    """Base class: ``delay(p)`` returns Δ(t, p) in seconds (independent of t here)."""

    def delay(self, p: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def instantaneous(self) -> bool:
        return False

    def describe(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_dict(self) -> dict[str, object]:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Instantaneous(Channel):
    """Δ ≡ 0: the packet arrives when it is sent (r_k = t_k)."""

    def delay(self, p: float) -> float:
        return 0.0

    @property
    def instantaneous(self) -> bool:
        return True

    def describe(self) -> str:
        return "instantaneous"

    def to_dict(self) -> dict[str, object]:
        return {"kind": "instantaneous"}


@dataclass(frozen=True)
class ConstantDelay(Channel):
    """Δ ≡ ``seconds`` for every packet."""

    seconds: float

    def delay(self, p: float) -> float:
        return self.seconds

    @property
    def instantaneous(self) -> bool:
        return self.seconds == 0.0

    def describe(self) -> str:
        return f"constant delay {self.seconds!r} s"

    def to_dict(self) -> dict[str, object]:
        return {"kind": "constant", "delay": self.seconds}


@dataclass(frozen=True)
class RateLimited(Channel):
    """Δ(t, p) = latency + (n·p + overhead_bits) / rate_bps: a link of ``rate_bps`` bits
    per second.

    ``overhead_bits``: the bits every packet carries beside its n·p payload bits (a packet
    header, a network frame's header, CRC and tag); 0 counts the payload alone, as the
    paper's n·p_k.
    """

    rate_bps: float
    n: int
    latency: float = 0.0
    overhead_bits: int = 0

    def delay(self, p: float) -> float:
        if self.overhead_bits:
            return self.latency + (self.n * p + self.overhead_bits) / self.rate_bps
        return self.latency + self.n * p / self.rate_bps

    def describe(self) -> str:
        extra = f" + {self.overhead_bits} bits" if self.overhead_bits else ""
        return f"rate-limited: {self.latency!r} s + (n*p{extra}) / {self.rate_bps!r} bit/s"

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "kind": "rate",
            "rate_bps": self.rate_bps,
            "latency": self.latency,
            "n": self.n,
        }
        if self.overhead_bits:
            out["overhead_bits"] = self.overhead_bits
        return out


#: the delay models of :class:`UnknownDelay` (``[channel] delay``)
UNKNOWN_DELAYS = ("uniform", "worst", "zero")


@dataclass(frozen=True)
class UnknownDelay(Channel):
    """Δ_k ∈ [0, ``bound``], unknown to both ends (docs/theory/timing-scheme.md §0).

    ``pattern`` ``"uniform"``: Δ_k drawn uniformly in [0, bound], seeded by the run's seed
    (:meth:`sampler`); ``"worst"``: Δ_k = bound for every packet, the pattern that lets the
    error grow longest before each jump (the derivation's worst case for the guarantee);
    ``"zero"``: Δ_k = 0 for every packet, the other end of the interval.
    Neither end reads Δ_k: the decoder knows only the reception times and the bound, the
    sensor the reception times from the acknowledgements. Only a coding scheme with the
    ``threshold_trigger`` capability can run over it; :meth:`delay` refuses.

    ``tick`` (``[channel] clock_tick``): the reception clock's resolution. ``None``: both
    ends read reception times exactly. A tick h > 0: a packet that arrives at t_s + Δ_k is
    taken in (decoded, acted on and acknowledged) at the clock's next reading,
    :func:`clock_reading` (t_s + Δ_k) ∈ [t_s + Δ_k, t_s + Δ_k + h), so both ends see
    multiples of h only, and the delay they live with is in [0, bound + h].
    """

    bound: float
    pattern: str = "uniform"
    tick: float | None = None

    def delay(self, p: float) -> float:
        raise ValueError(
            f"the channel's delay is unknown (in [0, {self.bound!r}] s, {self.pattern}): "
            "no end can compute Delta(p)"
        )

    def sampler(self, seed: int | None) -> Callable[[int], float]:
        """k ↦ Δ_k, the k-th packet's delay (k = 0: the zoom packet), a pure function of
        (seed, k): the same seed gives the same delays whatever the run does."""
        bound = float(self.bound)
        if self.pattern == "worst":
            return lambda k: bound
        if self.pattern == "zero":
            return lambda k: 0.0
        base = 0 if seed is None else int(seed)

        def draw(k: int) -> float:
            u = float(np.random.default_rng([base, 14, k]).random())
            return min(bound, u * bound)

        return draw

    def reading(self, t: float, t0: float) -> float:
        """The reception time t as both ends' clock reads it: t itself without a tick, else
        :func:`clock_reading` (t, t0, tick)."""
        return t if self.tick is None else clock_reading(t, t0=t0, tick=self.tick)

    def describe(self) -> str:
        clock = "" if self.tick is None else f", reception clock tick {self.tick!r} s"
        return f"unknown delay in [0, {self.bound!r}] s ({self.pattern}{clock})"

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "kind": "unknown",
            "delay": self.pattern,
            "delay_bound": self.bound,
        }
        if self.tick is not None:
            out["clock_tick"] = self.tick
        return out


def clock_reading(t: float, *, t0: float, tick: float) -> float:
    """The first reading t0 + k·tick (k ≥ 0 an integer, computed in binary64) at or after t.

    The reception clock of finite resolution (``[channel] clock_tick``): it starts at t0
    and reads only multiples of ``tick``; a packet arriving at t is taken in at this
    reading, by the decoder and, through its acknowledgement, by the sensor's replica. The
    reading is ≥ t and below t + tick (up to the rounding of t0 + k·tick), and a reading is
    its own reading (``clock_reading(clock_reading(t)) == clock_reading(t)``): k is the
    smallest integer whose t0 + k·tick is ≥ t, and t0 + k·tick rounds monotonically in k.

    Parameters
    ----------
    t : float
        The arrival time (s), ≥ t0.
    t0, tick : float
        The clock's origin (the zoom-in stage's t0, §0 of timing-scheme.md) and its
        resolution (s, > 0).

    Returns
    -------
    float
        t0 + k·tick.
    """
    k = max(math.ceil((t - t0) / tick), 0)
    while k > 0 and t0 + (k - 1) * tick >= t:
        k -= 1
    while t0 + k * tick < t:
        k += 1
    return t0 + k * tick
