"""Figures: one function per figure, ``f(result, ax=None) -> Axes``.

Each function draws one standard figure of a :class:`~bitrate_etc.result.SimulationResult`
on ``ax`` (a new pyplot figure when ``ax`` is None) and returns the axes, so figures
compose: call :func:`cumulative_bits` twice on one axes to compare two runs, as the
paper's Fig. 2b and 5b do.

================  ==============================================================
kind              figure
================  ==============================================================
``"V"``           V(x(t)) and V_d(t), log scale, transmission instants marked
``"b"``           the performance ratio b = V / V_d of (14), with the bound 1
``"de"``          d_e(t) of (12)/(26) against ‖x_e(t)‖∞ (log scale)
``"bits"``        bits per transmission n·p_k (and n·p̲_k), with the cap n·p̄
``"cumulative"``  cumulative bits (interpolated through (t_k, Σ n p_i)) against the
                  necessary bound B(t, t0) of (10) and the sufficient bound of
                  Corollary V.7
``"inter"``       inter-transmission times t_{k+1} − t_k against t_k
``"overview"``    all six on one figure
================  ==============================================================

matplotlib is imported only when a figure is drawn. :func:`save_standard_figures`
draws on :class:`matplotlib.figure.Figure` objects directly (the Agg canvas, no pyplot,
no GUI), so it is safe in scripts, servers and threads.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from .bounds import post_condition
from .rates import sufficient_bits_cor57

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .result import SimulationResult

__all__ = [
    "KINDS",
    "STANDARD",
    "bits_per_transmission",
    "cor57_bound",
    "cumulative_bits",
    "encoding_error",
    "inter_transmission_times",
    "new_figure",
    "overview",
    "performance_ratio",
    "plot",
    "save_figure",
    "save_standard_figures",
    "v_vd",
]

#: Colours (matplotlib's tab10, fixed so that every figure tells V from V_d alike).
C_V, C_VD, C_TX, C_BOUND_N, C_BOUND_S = "tab:blue", "tab:orange", "0.45", "tab:green", "tab:red"


def _axes(ax: Axes | None) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _fig, new = plt.subplots(figsize=(6.0, 3.6), layout="constrained")
    return new


def new_figure(ncols: int = 1, nrows: int = 1, *, width: float = 6.0, height: float = 3.6) -> Any:
    """A pyplot-free :class:`~matplotlib.figure.Figure` and its axes (Agg canvas)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width * ncols, height * nrows), layout="constrained")
    axs = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axs


def _tx_times(result: SimulationResult) -> np.ndarray:
    return np.array([tx.t for tx in result.transmissions], dtype=float)


def _mark_transmissions(ax: Axes, result: SimulationResult, *, label: bool = True) -> None:
    """Short ticks along the bottom of ``ax`` at each t_k."""
    t = _tx_times(result)
    if t.size == 0:
        return
    ax.plot(
        t,
        np.zeros_like(t),
        linestyle="none",
        marker="|",
        markersize=9,
        color=C_TX,
        transform=ax.get_xaxis_transform(),
        clip_on=False,
        label=r"transmission $t_k$" if label else None,
    )


def _xlim(ax: Axes, result: SimulationResult, margin: float = 0.0) -> None:
    """[t0, horizon], widened by ``margin`` of the span (so stems at t0+ stay visible)."""
    t0, h = result.design.t0, result.horizon
    pad = margin * (h - t0)
    ax.set_xlim(t0 - pad, h + pad)


def _finish(
    ax: Axes,
    result: SimulationResult,
    title: str | None,
    legend: Literal["upper right", "upper left", "lower right"],
    *,
    margin: float = 0.0,
    ncol: int = 1,
) -> Axes:
    """What every figure ends with: the time axis, a light grid, the legend, the title."""
    _xlim(ax, result, margin)
    ax.grid(True, alpha=0.3)
    ax.legend(loc=legend, fontsize="small", ncol=ncol)
    if title is not None:
        ax.set_title(title)
    return ax


# ============================================================================ figures


def v_vd(
    result: SimulationResult,
    ax: Axes | None = None,
    *,
    marks: bool = True,
    title: str | None = None,
) -> Axes:
    """V(x(t)) and V_d(t) of (7) on a log scale, transmission instants marked (Fig. 1, 3a)."""
    ax = _axes(ax)
    tr = result.trajectory
    ax.semilogy(tr.t, tr.Vd, color=C_VD, linestyle="--", linewidth=1.6, label=r"$V_d(t)$")
    ax.semilogy(tr.t, tr.V, color=C_V, linewidth=1.2, label=r"$V(x(t))$")
    if marks and result.transmissions:
        tk = _tx_times(result)
        vk = np.array([tx.b * tx.Vd for tx in result.transmissions])
        ax.semilogy(
            tk,
            vk,
            linestyle="none",
            marker="o",
            markersize=3.5,
            color=C_V,
            markerfacecolor="white",
            label=r"$V$ at $t_k$",
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$V$, $V_d$")
    return _finish(ax, result, title, "upper right")


def performance_ratio(
    result: SimulationResult, ax: Axes | None = None, *, title: str | None = None
) -> Axes:
    """b(t) = V(x(t)) / V_d(t) of (14): every theorem keeps it at or below 1."""
    ax = _axes(ax)
    tr = result.trajectory
    ax.plot(tr.t, tr.b, color=C_V, linewidth=1.2, label=r"$b(t) = V/V_d$")
    ax.axhline(1.0, color="k", linestyle=":", linewidth=1.0, label="bound 1")
    _mark_transmissions(ax, result)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$b = V / V_d$")
    top = max(1.0, float(np.nanmax(tr.b))) if tr.b.size else 1.0
    ax.set_ylim(0.0, top * 1.25)
    return _finish(ax, result, title, "upper right", ncol=3)


def encoding_error(
    result: SimulationResult, ax: Axes | None = None, *, title: str | None = None
) -> Axes:
    """d_e(t) (the decoder's bound on the encoding error) against ‖x_e(t)‖∞, log scale."""
    ax = _axes(ax)
    tr = result.trajectory
    ax.semilogy(tr.t, tr.de, color=C_VD, linestyle="--", linewidth=1.4, label=r"$d_e(t)$")
    xe = np.where(tr.xe_inf > 0, tr.xe_inf, np.nan)
    ax.semilogy(tr.t, xe, color=C_V, linewidth=1.0, label=r"$\|x_e(t)\|_\infty$")
    _mark_transmissions(ax, result)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("encoding error")
    return _finish(ax, result, title, "upper right")


def bits_per_transmission(
    result: SimulationResult,
    ax: Axes | None = None,
    *,
    title: str | None = None,
    color: str = C_V,
) -> Axes:
    """n·p_k at each t_k (stems), n·p̲_k where the policy sent more, and the cap n·p̄
    (Fig. 2a, 4a, 5a)."""
    ax = _axes(ax)
    d = result.design
    t = _tx_times(result)
    bits = np.array([tx.bits for tx in result.transmissions], dtype=float)
    low = np.array([d.n * tx.p_lower for tx in result.transmissions], dtype=float)
    if t.size:
        ax.vlines(t, 0.0, bits, color=color, linewidth=1.4)
        ax.plot(t, bits, "o", color=color, markersize=4, label=r"sent, $n\,p_k$")
        more = bits > low
        if np.any(more):
            ax.plot(
                t[more],
                low[more],
                "_",
                color=C_BOUND_S,
                markersize=10,
                markeredgewidth=1.6,
                label=r"minimum, $n\,p_{\mathrm{lower}}$",
            )
    ax.axhline(
        d.n * d.pbar,
        color="k",
        linestyle=":",
        linewidth=1.0,
        label=rf"cap $n\bar p = {d.n * d.pbar}$",
    )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("bits per transmission")
    ax.set_ylim(0.0, d.n * d.pbar * 1.15)
    return _finish(ax, result, title, "lower right", margin=0.015)


def cor57_bound(result: SimulationResult) -> np.ndarray:
    """The bound of Corollary V.7 at each t_k: n(p̲_k + Σ_{i<k} p_i) ≤ this.

    Uses b(t_k) and ε(t_k^-) of each transmission; valid without disturbance (ν = 0).
    With instantaneous communication T_M = 0.
    """
    d = result.design
    k, T_M, t0, eps0 = d.constants, d.T_M, d.t0, d.eps0
    cond = post_condition(k, "delayed", T_M)
    return np.array(
        [
            sufficient_bits_cor57(k, T_M, tx.t, t0, tx.b, tx.eps_minus, eps0, cond=cond)
            for tx in result.transmissions
        ],
        dtype=float,
    )


def _bounds_for(result: SimulationResult, bounds: str | Iterable[str]) -> set[str]:
    d = result.design
    if bounds == "auto":
        chosen = set()
        if d.V0 == 0.0:
            chosen.add("necessary")
        if d.nu == 0.0:
            chosen.add("cor57")
        return chosen
    if isinstance(bounds, str):
        bounds = [bounds]
    chosen = set(bounds)
    unknown = chosen - {"necessary", "cor57", "cor44"}
    if unknown:
        raise ValueError(f"unknown bound(s) {sorted(unknown)}; choose necessary, cor57, cor44")
    return chosen


def cumulative_bits(
    result: SimulationResult,
    ax: Axes | None = None,
    *,
    label: str | None = None,
    color: str = C_V,
    bounds: str | Iterable[str] = "auto",
    steps: bool = True,
    title: str | None = None,
) -> Axes:
    """Cumulative bits Σ_{i≤k} n p_i, interpolated linearly through the points (t_k, ·) as
    in the paper's Fig. 2b, 4b and 5b (the true count, piecewise constant, is drawn thin).

    ``bounds``: ``"auto"`` draws the necessary bound B(t, t0) of (10) (Proposition III.2)
    when V0 = 0 and the sufficient bound of Corollary V.7 at each t_k when ν = 0; or
    name them: any of ``"necessary"``, ``"cor57"``, ``"cor44"`` (Corollary IV.4, a line),
    or ``()`` for none.
    """
    ax = _axes(ax)
    d = result.design
    t = _tx_times(result)
    cum = np.cumsum([tx.bits for tx in result.transmissions]).astype(float)
    name = label or "cumulative bits"
    if t.size:
        ax.plot(t, cum, "-o", color=color, markersize=3, linewidth=1.4, label=name)
        if steps:
            ax.step(
                np.concatenate([[d.t0], t, [result.horizon]]),
                np.concatenate([[0.0], cum, [cum[-1]]]),
                where="post",
                color=color,
                linewidth=0.6,
                alpha=0.5,
            )
    chosen = _bounds_for(result, bounds)
    suffix = f", {label}" if label else ""
    if "necessary" in chosen:
        tt = np.linspace(d.t0, result.horizon, 200)
        nb = np.maximum(np.asarray(d.necessary_bits(tt), dtype=float), 0.0)
        ax.plot(
            tt,
            nb,
            color=C_BOUND_N,
            linestyle="-.",
            linewidth=1.3,
            label=r"necessary $B(t,t_0)$ (Prop. III.2)",
        )
    if "cor57" in chosen and t.size:
        ax.plot(
            t,
            cor57_bound(result),
            linestyle="--",
            marker="x",
            markersize=4,
            color=color if label else C_BOUND_S,
            alpha=0.8,
            linewidth=1.0,
            label="sufficient (Cor. V.7)" + suffix,
        )
    if "cor44" in chosen:
        tt = np.linspace(d.t0, result.horizon, 200)
        ax.plot(
            tt,
            np.asarray(d.sufficient_bits(tt), dtype=float),
            color=C_BOUND_S,
            linestyle=":",
            linewidth=1.3,
            label="sufficient (Cor. IV.4)",
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("cumulative bits")
    ax.set_ylim(bottom=0.0)
    return _finish(ax, result, title, "upper left", margin=0.015)


def inter_transmission_times(
    result: SimulationResult, ax: Axes | None = None, *, title: str | None = None
) -> Axes:
    """t_{k+1} − t_k against t_k for k ≥ 1 (Fig. 3b), with their mean and minimum."""
    ax = _axes(ax)
    t = _tx_times(result)
    if t.size >= 2:
        dt = np.diff(t)
        ax.vlines(t[:-1], 0.0, dt, color=C_V, linewidth=1.2)
        ax.plot(t[:-1], dt, "o", color=C_V, markersize=4, label=r"$t_{k+1} - t_k$")
        ax.axhline(
            float(np.mean(dt)),
            color=C_VD,
            linestyle="--",
            linewidth=1.0,
            label=f"mean {np.mean(dt):.4g} s",
        )
        ax.axhline(
            float(np.min(dt)),
            color=C_BOUND_S,
            linestyle=":",
            linewidth=1.0,
            label=f"min {np.min(dt):.4g} s",
        )
        ax.set_ylim(0.0, float(np.max(dt)) * 1.3)
    ax.set_xlabel(r"$t_k$ (s)")
    ax.set_ylabel("inter-transmission time (s)")
    return _finish(ax, result, title, "lower right", margin=0.015)


#: The single-axes figures, by kind.
KINDS: dict[str, Callable[..., Axes]] = {
    "V": v_vd,
    "b": performance_ratio,
    "de": encoding_error,
    "bits": bits_per_transmission,
    "cumulative": cumulative_bits,
    "inter": inter_transmission_times,
}

#: What :func:`save_standard_figures` writes, in order.
STANDARD: tuple[str, ...] = (*KINDS, "overview")


def overview(result: SimulationResult, fig: Figure | None = None) -> Figure:
    """All six standard figures on one 3 × 2 figure; returns the Figure."""
    if fig is None:
        fig, axs = new_figure(2, 3, width=6.0, height=3.3)
    else:
        axs = np.asarray(fig.subplots(3, 2, squeeze=False))
    for ax, kind in zip(axs.flat, KINDS, strict=True):
        KINDS[kind](result, ax)
    if result.title:
        fig.suptitle(result.title, fontsize="medium")
    return fig


def plot(result: SimulationResult, kind: str = "overview", **kwargs: Any) -> Any:
    """Draw the figure ``kind`` (see :data:`KINDS`; ``"overview"`` returns a Figure)."""
    if kind == "overview":
        fig = kwargs.pop("fig", None)
        if fig is None:
            import matplotlib.pyplot as plt

            fig = plt.figure(figsize=(12.0, 9.9), layout="constrained")
        return overview(result, fig, **kwargs)
    try:
        f = KINDS[kind]
    except KeyError:
        raise ValueError(
            f"unknown figure kind {kind!r}; choose from {', '.join(STANDARD)}"
        ) from None
    return f(result, **kwargs)


def save_figure(
    fig: Figure, base: str | Path, formats: Sequence[str] = ("png", "pdf")
) -> list[Path]:
    """Write ``fig`` as ``base.png``, ``base.pdf`` ...; returns the paths.

    The layout (constrained layout: about a third of the time of a save) is computed for
    the first format and kept for the others; the figure's layout engine is restored after.
    """
    paths = []
    engine = fig.get_layout_engine()
    try:
        for i, fmt in enumerate(formats):
            p = Path(f"{base}.{fmt}")
            fig.savefig(p, dpi=150 if fmt == "png" else None, metadata=_metadata(fmt))
            paths.append(p)
            if i == 0 and engine is not None:
                fig.set_layout_engine("none")
    finally:
        if engine is not None:
            fig.set_layout_engine(engine)
    return paths


def _metadata(fmt: str) -> dict[str, Any] | None:
    # Reproducible files: no creation date in PDFs, no software stamp churn.
    if fmt == "pdf":
        return {"CreationDate": None, "Creator": "bitrate-etc"}
    if fmt == "png":
        return {"Software": "bitrate-etc"}
    return None


def save_standard_figures(
    result: SimulationResult,
    out_dir: str | Path,
    *,
    formats: Sequence[str] = ("png", "pdf"),
    kinds: Iterable[str] = STANDARD,
    subdir: str | None = "figures",
) -> list[Path]:
    """Draw the standard figures of ``result`` into ``out_dir/figures`` (PNG and PDF).

    Files are named after the kind (``V.png``, ``cumulative.pdf``, ``overview.png``).
    """
    folder = Path(out_dir) / subdir if subdir else Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for kind in kinds:
        if kind == "overview":
            fig = overview(result)
        elif kind in KINDS:
            fig, axs = new_figure()
            KINDS[kind](result, axs[0, 0])
            if result.title:
                fig.suptitle(result.title, fontsize="small")
        else:
            raise ValueError(f"unknown figure kind {kind!r}; choose from {', '.join(STANDARD)}")
        written += save_figure(fig, folder / kind, formats)
    return written
