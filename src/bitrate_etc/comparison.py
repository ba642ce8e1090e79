"""The four loops on one plant and one initial state: event / time-triggered × hypercube / modal
(and, on request, the timing scheme's event-triggered loop over a channel of unknown delay).

:func:`compare` runs them and returns one :class:`LoopRow` per loop (bits per second over
the horizon and over its second half, transmissions, minimum inter-transmission time, the
worst V/V_d, and the necessary bound B(t, t0) of (10) at the horizon); :func:`plot_compare`
draws the four cumulative-bit curves against B(t, t0).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ._linalg import FloatArray
from .build import design_from_experiment
from .design import Design
from .errors import BitrateEtcError
from .experiment import Experiment
from .loop import simulate
from .timetriggered import design_periodic, simulate_periodic

__all__ = ["CompareResult", "LoopRow", "compare", "plot_compare"]


@dataclass(frozen=True)
class LoopRow:
    loop: str  # "event / hypercube", ...
    trigger: str  # "event" | "time"
    quantizer: str
    status: str  # "success", "violation", or "n/a: reason"
    total_bits: int = 0
    rate_bps: float = math.nan
    rate_second_half_bps: float = math.nan
    transmissions: int = 0
    min_inter_transmission: float = math.nan
    worst_b: float = math.nan
    necessary_bits: float = math.nan  # B(H, t0) of (10)
    ratio_to_bound: float = math.nan  # total_bits / B(H, t0)
    min_margin_bits: float = math.nan  # min over t_k of (bits sent up to t_k) − B(t_k, t0)
    note: str = ""
    times: tuple[float, ...] = field(default=(), repr=False)
    bits: tuple[int, ...] = field(default=(), repr=False)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("times")
        d.pop("bits")
        return d


@dataclass(frozen=True)
class CompareResult:
    title: str
    horizon: float
    t0: float
    rows: tuple[LoopRow, ...]
    design: Design = field(repr=False)

    def necessary(self, t: FloatArray | float) -> FloatArray | float:
        return self.design.necessary_bits(t)

    def note(self) -> str:
        """What the table's columns bound, and what they do not."""
        return (
            f"bit/s, 2nd half: the rate over [{self.horizon / 2:g}, {self.horizon:g}] s. The "
            "necessary rate of Proposition III.2 bounds the bits sent from t0 (B(t, t0) of "
            "(10), the column B and 'bits / B'), not the rate over a window: a second half "
            "below it is no violation. 1 − max V/V_d is the worst performance margin (>= 0: "
            "V <= V_d held)."
        )

    def table(self) -> str:
        """The comparison as a Markdown table."""
        H = self.horizon
        head = (
            "| loop | bits | bit/s | bit/s, 2nd half | tx | min gap (s) | 1 − max V/V_d "
            f"| B({H:g}, t0) | bits / B | min over t_k of bits − B | status |"
        )
        lines = [head, "|" + "---|" * 11]
        for r in self.rows:
            if r.status.startswith("n/a"):
                lines.append(f"| {r.loop} | – | – | – | – | – | – | – | – | – | {r.status} |")
                continue
            lines.append(
                f"| {r.loop} | {r.total_bits} | {r.rate_bps:.3f} | {r.rate_second_half_bps:.3f} "
                f"| {r.transmissions} | {r.min_inter_transmission:.4g} | {1.0 - r.worst_b:.2e} "
                f"| {r.necessary_bits:.1f} | {r.ratio_to_bound:.4f} | {r.min_margin_bits:.1f} "
                f"| {r.status}{' (' + r.note + ')' if r.note else ''} |"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {
            "title": self.title,
            "horizon": self.horizon,
            "t0": self.t0,
            "necessary_rate_bps": self.design.necessary_rate_bps,
            "rows": [r.to_dict() for r in self.rows],
        }


def _row(
    loop: str,
    trigger: str,
    quantizer: str,
    status: str,
    times: list[float],
    bits: list[int],
    design: Design,
    horizon: float,
    worst_b: float,
    note: str = "",
) -> LoopRow:
    t0 = design.t0
    span = horizon - t0
    tt = np.array(times)
    bb = np.array(bits, dtype=float)
    total = int(bb.sum())
    half = t0 + span / 2.0
    second = float(bb[tt > half].sum()) if tt.size else 0.0
    gaps = np.diff(tt)
    B_H = float(design.necessary_bits(horizon))
    cum = np.cumsum(bb)
    margin = float(np.min(cum - np.asarray(design.necessary_bits(tt)))) if tt.size else math.nan
    return LoopRow(
        loop=loop,
        trigger=trigger,
        quantizer=quantizer,
        status=status,
        total_bits=total,
        rate_bps=total / span,
        rate_second_half_bps=second / (span / 2.0),
        transmissions=int(tt.size),
        min_inter_transmission=float(gaps.min()) if gaps.size else math.nan,
        worst_b=worst_b,
        necessary_bits=B_H,
        ratio_to_bound=total / B_H if B_H > 0 else math.nan,
        min_margin_bits=margin,
        note=note,
        times=tuple(float(v) for v in tt),
        bits=tuple(int(v) for v in bb),
    )


def compare(
    experiment: Experiment,
    *,
    horizon: float | None = None,
    eps_floor: float = 1.0,
    timing_delay: float | None = None,
) -> CompareResult:
    """Run event / time-triggered × hypercube / modal on the experiment's plant and x(t0).

    The experiment's own ``[quantizer]`` is ignored: both are run. The time-triggered
    loops need ν = 0 (``n/a`` otherwise); see :mod:`bitrate_etc.timetriggered`.

    ``timing_delay`` = γ (s) adds the row ``event / timing``: the timing scheme over a
    channel of delay unknown to both ends, Δ_k uniform in [0, γ] (seeded by
    ``simulation.seed``, 0 if unset), zoom packet included in its bits. An experiment of
    the timing scheme itself gets that row with its own channel, and the other four loops
    run on its plant with the bounded trigger and an instantaneous channel (the best case
    for them: a delay only costs them).
    """
    H = float(experiment.simulation.horizon if horizon is None else horizon)
    rows: list[LoopRow] = []
    timing_exp: Experiment | None = None
    if experiment.simulation.trigger == "threshold" or experiment.quantizer.kind == "timing":
        timing_exp = experiment
        experiment = experiment.with_updates(
            {
                "simulation.trigger": "bounded",
                "channel.delay": 0.0,
                "channel.delay_bound": None,
                "quantizer.kind": "hypercube",
            }
        )
    if timing_delay is not None:
        timing_exp = (timing_exp or experiment).with_updates(
            {
                "simulation.trigger": "threshold",
                "quantizer.kind": "timing",
                "channel.delay": "uniform",
                "channel.delay_bound": float(timing_delay),
                "channel.T_M": "auto",
            }
        )
    if timing_exp is not None and timing_exp.simulation.seed is None:
        timing_exp = timing_exp.with_updates({"simulation.seed": 0})
    base: Design | None = None
    for kind in ("hypercube", "modal"):
        exp = experiment.with_updates({"quantizer.kind": kind, "simulation.horizon": H})
        try:
            design = design_from_experiment(exp)
        except BitrateEtcError as exc:
            rows.append(LoopRow(f"event / {kind}", "event", kind, f"n/a: {exc}"))
            rows.append(LoopRow(f"time / {kind}", "time", kind, f"n/a: {exc}"))
            continue
        if base is None and kind == "hypercube":
            base = design
        res = simulate(exp)
        rows.append(
            _row(
                f"event / {kind}",
                "event",
                kind,
                str(res.status),
                [tx.t for tx in res.transmissions],
                [tx.bits for tx in res.transmissions],
                design,
                H,
                res.summary.max_performance_ratio,
            )
        )
        if design.nu != 0 or design.trigger == "delayed" or design.channel.delay(1) != 0:
            rows.append(
                LoopRow(
                    f"time / {kind}",
                    "time",
                    kind,
                    "n/a: the baseline is derived for nu = 0 and instantaneous channels",
                )
            )
            continue
        try:
            pd = design_periodic(design, eps_floor=eps_floor)
        except BitrateEtcError as exc:
            rows.append(LoopRow(f"time / {kind}", "time", kind, f"n/a: {exc}"))
            continue
        pr = simulate_periodic(design, pd, H)
        ok = pr.max_b <= 1.0 and pr.sync_err <= 1e-9
        rows.append(
            _row(
                f"time / {kind}",
                "time",
                kind,
                "success" if ok else "violation",
                list(pr.times),
                list(pr.bits),
                design,
                H,
                pr.max_b,
                note=f"h = {pd.h:g} s, {list(pd.alloc)} bits per "
                + ("coordinate" if kind == "hypercube" else "block coordinate")
                + f", first packet {pd.first_bits} bits",
            )
        )
    if timing_exp is not None:
        rows.append(_timing_row(timing_exp.with_updates({"simulation.horizon": H}), H))
    if base is None:
        base = design_from_experiment(experiment)
    return CompareResult(
        title=experiment.title,
        horizon=H,
        t0=base.t0,
        rows=tuple(rows),
        design=base,
    )


def _timing_row(exp: Experiment, H: float) -> LoopRow:
    ch = exp.channel
    label = "event / timing"
    try:
        design = design_from_experiment(exp)
    except BitrateEtcError as exc:
        return LoopRow(label, "event", "timing", f"n/a: {exc}")
    res = simulate(exp)
    zoom = res.transmissions[0].bits if res.transmissions else 0
    return _row(
        label,
        "event",
        "timing",
        str(res.status),
        [tx.t for tx in res.transmissions],
        [tx.bits for tx in res.transmissions],
        design,
        H,
        res.summary.max_performance_ratio,
        note=f"delay {ch.delay} in [0, {ch.delay_bound:g}] s unknown to both ends, seed "
        f"{res.seed}; zoom packet {zoom} bits at t0",
    )


def plot_compare(result: CompareResult, ax: Any = None) -> Any:
    """The four cumulative-bit curves against B(t, t0) of (10)."""
    import matplotlib

    if ax is None:
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        _fig, ax = plt.subplots(figsize=(7, 4.5))
    t = np.linspace(result.t0, result.horizon, 800)
    B = np.asarray(result.necessary(t))
    ax.plot(t, np.maximum(B, 0.0), "k--", lw=1.2, label="necessary B(t, t0), eq. (10)")
    styles = {
        "event / hypercube": "C0-",
        "event / modal": "C1-",
        "time / hypercube": "C0:",
        "time / modal": "C1:",
        "event / timing": "C2-",
    }
    for r in result.rows:
        if r.status.startswith("n/a") or not r.times:
            continue
        ts = np.concatenate([[result.t0], np.array(r.times), [result.horizon]])
        cum = np.concatenate([[0], np.cumsum(r.bits), [sum(r.bits)]])
        ax.step(
            ts, cum, styles.get(r.loop, "-"), where="post", label=f"{r.loop}: {r.total_bits} bits"
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("cumulative payload bits")
    ax.set_title(result.title or "compare", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return ax
