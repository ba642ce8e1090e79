"""A time-triggered baseline at equal guarantee: sample every h with fixed bits.

The sampler cannot wait for b = 1, so it must be safe from the worst case b(t_k) = 1 at
every sample. Lemma IV.1 then guarantees V ≤ V_d on [t_k, t_k + h] if ε(t_k) ≤ ε*(h) with

    ε*(h) = (1 − a_b(h) − a_0(h)) / a_ε(h),    b̃(h, 1, ε) = a_b(h) + a_ε(h) ε + a_0(h),

because b̃(τ, 1, ε) − 1 has the sign of f1 − f2, which is 0 at τ = 0 and decreases, then
increases (proof of Lemma V.2): it is ≤ 0 on [0, h] iff it is ≤ 0 at h. The uncertainty
must not grow from sample to sample (ν = 0):

* hypercube: ε(t_{k+1}^-) ≤ ‖e^{Ah}‖∞ e^{βh/2} ε(t_k), so p = ⌈log2(‖e^{Ah}‖∞ e^{βh/2})⌉
  bits per coordinate keep ε(t_{k+1}) ≤ ε(t_k);
* modal: block g needs r_g ‖e^{J_g h}‖₂ e^{βh/2} ≤ 1 with r_g = √m_g / 2^{p_g} (p_g ≥ 1)
  or 1 (p_g = 0), so p_g = 0 if ‖e^{J_g h}‖₂ e^{βh/2} ≤ 1, else ⌈log2(√m_g ‖e^{J_g h}‖₂ e^{βh/2})⌉.

At t0 one larger packet brings ε(t0) down to ε*(h) (at most n·p̄ bits). The period is
chosen to minimize the steady rate (Σ bits per sample) / h over h ≤ h_max, with h_max the
largest h with ε*(h) ≥ ``eps_floor`` (default 1: the paper's post-transmission condition
(20), ε(t_k) ≤ 1; with ``eps_floor`` → 0 the period can grow until the first packet hits
n·p̄ — see docs/compare.md for both). Only ν = 0 is supported.

:func:`simulate_periodic` runs the loop exactly (closed-form flow, real packets through the
same encoder / decoder as the event-triggered loops) and checks V ≤ V_d on a dense grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import bounds as bd
from ._linalg import FloatArray
from .coding.endpoints import endpoints
from .design import Design
from .disturbance import ZeroDisturbance
from .errors import InfeasibleDesign
from .flow import LinearFlow

__all__ = ["PeriodicDesign", "PeriodicResult", "design_periodic", "eps_star", "simulate_periodic"]


def eps_star(design: Design, h: float) -> float:
    """ε*(h): the largest ε(t_k) with b̃(τ, 1, ε) ≤ 1 for all τ ∈ [0, h] (Lemma IV.1)."""
    a_b, a_e, a_0 = bd.btilde_coefficients(design.constants, h)
    return (1.0 - a_b - a_0) / a_e


@dataclass(frozen=True)
class PeriodicDesign:
    quantizer: str
    h: float
    alloc: tuple[int, ...]  # bits per coordinate: per coordinate (hypercube) or per block
    bits_per_sample: int
    eps_star: float
    first_alloc: tuple[int, ...]
    first_bits: int

    @property
    def rate_bps(self) -> float:
        """The steady rate, bits per sample / h."""
        return self.bits_per_sample / self.h


def _alloc_for(design: Design, h: float) -> tuple[int, ...] | None:
    return design.coding.periodic_alloc(h, design.beta, design.pbar)


def _bits(design: Design, alloc: tuple[int, ...]) -> int:
    return design.coding.payload_bits(alloc)


def _first(design: Design, es: float) -> tuple[int, ...] | None:
    """The packet at t0 that brings ε(t0) to ≤ ε*(h) (``None`` beyond n·p̄ bits)."""
    root = design.c * math.sqrt(design.Vd0)
    return design.coding.initial_alloc(design.de0, root * es, design.n * design.pbar)


def design_periodic(
    design: Design,
    *,
    h_max: float = 5.0,
    steps: int = 1000,
    eps_floor: float = 1.0,
) -> PeriodicDesign:
    """The period h (on a grid of ``steps`` points in (0, h_max]) and bits of least rate."""
    if design.nu != 0:
        raise InfeasibleDesign(
            "the time-triggered baseline is derived for nu = 0 only", parameter="disturbance.nu"
        )
    best: PeriodicDesign | None = None
    for i in range(1, steps + 1):
        h = h_max * i / steps
        es = eps_star(design, h)
        if not es >= eps_floor or es <= 0:
            break  # ε* decreases in h
        alloc = _alloc_for(design, h)
        if alloc is None:
            break
        first = _first(design, es)
        if first is None:
            break
        cand = PeriodicDesign(
            quantizer=design.quantizer,
            h=h,
            alloc=alloc,
            bits_per_sample=_bits(design, alloc),
            eps_star=es,
            first_alloc=first,
            first_bits=_bits(design, first),
        )
        if best is None or cand.rate_bps < best.rate_bps - 1e-12:
            best = cand
    if best is None:
        raise InfeasibleDesign(
            f"no period h in (0, {h_max}] keeps eps*(h) >= {eps_floor} within n*pbar bits",
            parameter="channel.pbar",
        )
    return best


@dataclass(frozen=True)
class PeriodicResult:
    times: FloatArray  # sample times
    bits: tuple[int, ...]  # payload bits per sample
    max_b: float  # max V/V_d on the dense grid and at the samples
    sync_err: float  # encoder vs decoder x̂ (relative)
    horizon: float
    grid_t: FloatArray
    grid_b: FloatArray

    @property
    def total_bits(self) -> int:
        return int(sum(self.bits))


def simulate_periodic(
    design: Design, pd: PeriodicDesign, horizon: float, *, sub: int = 32
) -> PeriodicResult:
    """Run the periodic loop exactly from the design's initial state (ν = 0)."""
    n = design.n
    flow = LinearFlow(design, ZeroDisturbance(n))
    enc, dec = endpoints(design)
    z = np.concatenate([design.x0, design.x0 - design.xhat0])  # (x, x_e): flow.LinearFlow
    Eh = flow.expm(pd.h / sub)
    t = design.t0
    times: list[float] = []
    bits: list[int] = []
    gt: list[float] = []
    gb: list[float] = []
    sync = 0.0
    k = 0
    P = design.P
    while t <= horizon + 1e-12:
        alloc = pd.first_alloc if k == 0 else pd.alloc
        pkt = enc.encode(z[n:], t, alloc)
        xd = dec.receive(pkt, t)
        enc.deliver(t)
        sync = max(
            sync, float(np.max(np.abs(enc.xhat_r - xd))) / max(1.0, float(np.max(np.abs(xd))))
        )
        z = z.copy()
        z[n:] = enc.residual  # x stays; x̂ = x − x_e is the decoder's xd to rounding
        times.append(t)
        bits.append(_bits(design, alloc))
        k += 1
        t_next = design.t0 + k * pd.h
        zz = z
        for j in range(1, sub + 1):
            zz = Eh @ zz
            tj = t + j * pd.h / sub
            if tj > horizon + 1e-12:
                break
            xx = zz[:n]
            gt.append(tj)
            gb.append(float(xx @ P @ xx) / design.Vd(tj))
        z = flow.expm(pd.h) @ z if t_next <= horizon + 1e-12 else zz
        t = t_next
    gb_arr = np.array(gb)
    return PeriodicResult(
        times=np.array(times),
        bits=tuple(bits),
        max_b=float(np.max(gb_arr)) if gb_arr.size else 0.0,
        sync_err=sync,
        horizon=horizon,
        grid_t=np.array(gt),
        grid_b=gb_arr,
    )
