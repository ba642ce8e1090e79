"""``bitrate-etc sweep-report DIR``: the figures a researcher draws first, and a table.

* ``rate.<fmt>``: bits per second against the first swept number (``channel.pbar`` when
  swept), one line per value of the other swept keys (mean over the Monte Carlo runs,
  bars from min to max), beside the necessary rate of Proposition III.2;
* ``inter_transmission.<fmt>``: the distribution of the inter-transmission times
  ``t_{k+1} - t_k`` per grid point (box plots over every run's transmissions);
* ``margin.<fmt>``: the worst ``max V/V_d`` per grid point (at most 1 by design), labelled
  with the margin 1 - max V/V_d;
* ``summary.csv`` and ``summary.md``: one row per grid point.

The folder may hold a sweep still running or interrupted: what is stored is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..build import design_from_experiment
from ..experiment import Experiment, parse_experiment
from .store import load_results

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["SweepReport", "summary_table", "write_report"]

_OK = ("success", "violation")


@dataclass
class SweepReport:
    title: str
    table: pd.DataFrame
    files: list[Path] = field(default_factory=list)

    #: the columns printed (``summary.md``, ``bitrate-etc sweep-report``): those of
    #: ``summary.csv`` but ``max V/Vd``, which prints as 1 for a worst V/V_d of 1 - 1e-12 and
    #: reads like a violation; ``margin`` (1 - max V/Vd) says it in scientific notation
    @property
    def shown(self) -> list[str]:
        return [str(c) for c in self.table.columns if c != "max V/Vd"]

    @staticmethod
    def format_cell(v: Any, column: str = "") -> str:
        if isinstance(v, float | np.floating):
            if math.isnan(v):
                return ""
            return f"{v:.2e}" if column == "margin" else f"{v:.6g}"
        return str(v)


def _short(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def _label(point: dict[str, Any]) -> str:
    return ", ".join(f"{_short(k)}={v}" for k, v in point.items()) or "all runs"


def _necessary_rate(base: Experiment, point: dict[str, Any]) -> float:
    try:
        exp = base.with_updates(point) if point else base
        return float(design_from_experiment(exp, strict=False).necessary_rate_bps)
    except Exception:
        return float("nan")


def _points(runs: pd.DataFrame, grid_keys: list[str]) -> dict[int, dict[str, Any]]:
    out: dict[int, dict[str, Any]] = {}
    if runs.empty:
        return out
    firsts = runs.sort_values("run_id").groupby("point", sort=True).first()
    for p, row in firsts.iterrows():
        out[int(cast(Any, p))] = {k: _plain(row[k]) for k in grid_keys}
    return out


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def inter_transmission_times(tx: pd.DataFrame) -> pd.DataFrame:
    """``run_id, dt``: t_{k+1} - t_k of every run."""
    import pandas as pd

    if tx.empty:
        return pd.DataFrame({"run_id": [], "dt": []})
    s = tx.sort_values(["run_id", "k"])
    dt = s.groupby("run_id")["t"].diff()
    return pd.DataFrame({"run_id": s["run_id"], "dt": dt}).dropna()


def summary_table(
    runs: pd.DataFrame, grid_keys: list[str], base: Experiment | None
) -> pd.DataFrame:
    """One row per grid point: the grid values, the statuses, rates, times and margin.

    Columns: ``point``, the grid keys, ``runs``, ``success``, ``violation``, ``failed``
    (infeasible, invalid or error), ``rate mean`` / ``rate max`` (bit/s over the runs that
    ran), ``necessary rate`` (Prop. III.2, bit/s), ``count mean``, ``mean dt`` (mean of the
    runs' mean inter-transmission times, s), ``min dt`` (smallest inter-transmission time,
    s), ``max V/Vd`` (the worst V/V_d, at most 1 by design) and ``margin`` (1 - max V/Vd,
    printed in scientific notation: a margin of 1e-12 is a run that held, not a violation).
    """
    import pandas as pd

    points = _points(runs, grid_keys)
    rows = []
    for p, point in points.items():
        g = runs[runs["point"] == p]
        ok = g[g["status"].isin(_OK)]
        row: dict[str, Any] = {"point": p, **{k: _cell(v) for k, v in point.items()}}
        row["runs"] = len(g)
        for st in ("success", "violation"):
            row[st] = int((g["status"] == st).sum())
        row["failed"] = int((~g["status"].isin(_OK)).sum())
        row["rate mean"] = float(ok["rate_bps"].mean()) if len(ok) else math.nan
        row["rate max"] = float(ok["rate_bps"].max()) if len(ok) else math.nan
        row["necessary rate"] = _necessary_rate(base, point) if base is not None else math.nan
        row["count mean"] = float(ok["count"].mean()) if len(ok) else math.nan
        row["mean dt"] = float(ok["mean_inter_transmission"].mean()) if len(ok) else math.nan
        row["min dt"] = float(ok["min_inter_transmission"].min()) if len(ok) else math.nan
        row["max V/Vd"] = float(ok["max_performance_ratio"].max()) if len(ok) else math.nan
        row["margin"] = 1.0 - row["max V/Vd"]
        rows.append(row)
    return pd.DataFrame(rows)


def _cell(v: Any) -> Any:
    return str(v) if isinstance(v, list | dict) else v


def _x_key(grid: dict[str, list[Any]]) -> str | None:
    def numeric(vals: list[Any]) -> bool:
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals)

    if "channel.pbar" in grid and numeric(grid["channel.pbar"]) and len(grid["channel.pbar"]) > 1:
        return "channel.pbar"
    for k, vals in grid.items():
        if numeric(vals) and len(vals) > 1:
            return k
    return None


def _markdown(df: pd.DataFrame, cols: list[str]) -> str:
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---:" for _ in cols) + "|"]
    for _, row in df.iterrows():
        cells = [SweepReport.format_cell(row[c], c) for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_report(
    directory: str | Path, out: str | Path | None = None, *, fmt: str = "png"
) -> SweepReport:
    """Draw the figures and write the tables of a sweep folder into ``out`` (``DIR/report``)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    root = Path(directory)
    runs, tx, manifest = load_results(root)
    spec = manifest["spec"]
    grid: dict[str, list[Any]] = spec.get("grid", {})
    grid_keys = list(grid)
    try:
        base: Experiment | None = parse_experiment(manifest["base"], source=f"{root}/sweep.json")
    except Exception:
        base = None
    dest = Path(out) if out is not None else root / "report"
    dest.mkdir(parents=True, exist_ok=True)
    table = summary_table(runs, grid_keys, base)
    title = spec.get("title") or (base.title if base is not None else "") or str(root)
    rep = SweepReport(title=title, table=table)
    points = _points(runs, grid_keys)
    ok = runs[runs["status"].isin(_OK)]

    # ---------------------------------------------------------------- rate
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    xk = _x_key(grid)
    if xk is not None and not table.empty:
        others = [k for k in grid_keys if k != xk]
        series: dict[tuple[Any, ...], list[int]] = {}
        for p, point in points.items():
            series.setdefault(tuple(str(point[k]) for k in others), []).append(p)
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for i, (skey, pts) in enumerate(series.items()):
            color = colors[i % len(colors)]
            pts = sorted(pts, key=lambda q: points[q][xk])
            xs = np.array([points[q][xk] for q in pts], dtype=float)
            stats = [ok[ok["point"] == q]["rate_bps"] for q in pts]
            mean = np.array([s.mean() if len(s) else np.nan for s in stats])
            lo = np.array([s.min() if len(s) else np.nan for s in stats])
            hi = np.array([s.max() if len(s) else np.nan for s in stats])
            label = ", ".join(f"{_short(k)}={v}" for k, v in zip(others, skey, strict=True))
            ax.errorbar(
                xs,
                mean,
                yerr=[mean - lo, hi - mean],
                color=color,
                marker="o",
                capsize=3,
                label=(label + " " if label else "") + "rate_bps (mean, min-max)",
            )
            nec = table.set_index("point").loc[pts, "necessary rate"].to_numpy(dtype=float)
            ax.plot(
                xs, nec, color=color, ls="--", label=(label + " " if label else "") + "necessary"
            )
        ax.set_xlabel(xk)
    else:
        labels = [_label(points[p]) for p in points]
        xs = np.arange(len(labels), dtype=float)
        means = [ok[ok["point"] == p]["rate_bps"].mean() for p in points]
        ax.plot(xs, means, "o", label="rate_bps (mean)")
        if not table.empty:
            ax.plot(xs, table["necessary rate"], "k_", ms=20, label="necessary")
        ax.set_xticks(xs, labels, rotation=30, ha="right")
    ax.set_ylabel("bits per second")
    ax.set_title("Bit rate of the runs and the necessary rate (Prop. III.2)", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    rep.files.append(_save(fig, dest / f"rate.{fmt}"))
    plt.close(fig)

    # ---------------------------------------------------------------- inter-transmission
    fig, ax = plt.subplots(figsize=(max(6.4, 0.6 * len(points) + 2), 4.2))
    dts = inter_transmission_times(tx)
    by_run = dts.merge(runs[["run_id", "point"]], on="run_id") if not dts.empty else None
    data, labels = [], []
    for p, point in points.items():
        if by_run is not None:
            vals = by_run[by_run["point"] == p]["dt"].to_numpy()
        else:
            vals = ok[ok["point"] == p]["mean_inter_transmission"].dropna().to_numpy()
        data.append(vals if len(vals) else np.array([np.nan]))
        labels.append(_label(point))
    if data:
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(np.arange(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("t_{k+1} - t_k (s)")
    ax.set_title(
        "Inter-transmission times per grid point"
        + ("" if by_run is not None else " (run means: no transmissions stored)"),
        fontsize=10,
    )
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    rep.files.append(_save(fig, dest / f"inter_transmission.{fmt}"))
    plt.close(fig)

    # ---------------------------------------------------------------- margin
    fig, ax = plt.subplots(figsize=(max(6.4, 0.6 * len(points) + 2), 4.2))
    if not table.empty:
        xs = np.arange(len(table), dtype=float)
        worst = table["max V/Vd"].to_numpy(dtype=float)
        ax.bar(xs, worst, color=["C3" if w > 1 else "C0" for w in np.nan_to_num(worst)])
        ax.axhline(1.0, color="k", ls="--", lw=1, label="V = V_d")
        ax.set_xticks(
            xs, [_label(points[p]) for p in table["point"]], rotation=30, ha="right", fontsize=7
        )
        finite = worst[np.isfinite(worst)]
        lo_y = min(0.9 * finite.min(), 0.9) if finite.size else 0.9
        if finite.size:
            ax.set_ylim(lo_y, max(1.05, 1.02 * finite.max()))
        for x, w in zip(xs, worst, strict=True):
            ok_w = bool(np.isfinite(w))
            ax.text(
                x,
                lo_y,
                f" margin {1.0 - w:.2e}" if ok_w else " no run ran",
                rotation=90,
                ha="center",
                va="bottom",
                fontsize=7,
                color="white" if ok_w else "black",
            )
        ax.legend(fontsize=7)
    ax.set_ylabel("max V/V_d over the runs")
    ax.set_title("Worst performance margin per grid point", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    rep.files.append(_save(fig, dest / f"margin.{fmt}"))
    plt.close(fig)

    # ---------------------------------------------------------------- tables
    csv = dest / "summary.csv"
    table.to_csv(csv, index=False)
    md = dest / "summary.md"
    md.write_text(f"# {title}\n\n" + _markdown(table, rep.shown), encoding="utf-8")
    rep.files += [csv, md]
    return rep


def _save(fig: Any, path: Path) -> Path:
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=130)
    tmp.replace(path)
    return path
