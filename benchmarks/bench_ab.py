"""A/B: ``simulate`` of this tree against another revision, in one process.

Run: ``python benchmarks/bench_ab.py REV`` (REV a git revision of this repository, e.g.
the commit before a change), or ``python benchmarks/bench_ab.py REV --examples`` for every
experiment file under ``examples/`` (but the sweeps and the network's) instead of the paper's
five scenarios, each read by both revisions from this tree and run whole
(``simulate(experiment)``, the design included; a file the revision cannot read is
skipped). The other revision's ``src/bitrate_etc`` is exported with
``git archive`` into a temporary folder and imported under another package name (the
package imports itself only relatively), so both run in this process, on the same machine
state, in interleaved rounds; each runs the scenario files of its own revision. Reported:
per scenario, the median time of each and their ratio (this tree / REV; below 1 is
faster), and the events of both. ``--ensemble``: the reproduction's ensemble (its first
21 members, 11 interleaved rounds) by both, the CPU time per run.
"""

from __future__ import annotations

import importlib
import io
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

# the compiled kernels as a benchmark measures them: compiled here where numba's cache
# lacks them, not left to a background compilation (bitrate_etc._numba)
os.environ.setdefault("BITRATE_ETC_JIT", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

SCENARIOS = ["inst-p12", "inst-p20", "delayed-disturbed", "delayed-sim1", "delayed-sim2"]


def _import_revision(rev: str) -> object:
    data = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "src/bitrate_etc"],
        check=True,
        capture_output=True,
    ).stdout
    tmp = Path(tempfile.mkdtemp(prefix="bitrate-ab-"))
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(tmp, filter="data")
    (tmp / "src" / "bitrate_etc").rename(tmp / "bitrate_etc_ab")
    sys.path.insert(0, str(tmp))
    return importlib.import_module("bitrate_etc_ab")


def _design(mod: Any, exp: Any) -> Any:
    """The design of ``exp`` by a revision's package: ``design_from_experiment`` (or, in
    revisions before the record was split from its building, ``Design.from_experiment``)."""
    build = getattr(mod, "design_from_experiment", None)
    return build(exp) if build is not None else mod.Design.from_experiment(exp)


def _row(name: str, runs: dict[str, Callable[[], Any]], rounds: int) -> tuple[Any, ...]:
    """(name, REV's median s, this tree's, their ratio, REV's transmissions, this tree's):
    ``runs`` ("new", "old") each one simulation, in interleaved rounds (the order alternates)."""
    times: dict[str, list[float]] = {"new": [], "old": []}
    counts = {}
    for i in range(rounds):
        for k in ("new", "old") if i % 2 == 0 else ("old", "new"):
            t0 = time.perf_counter()
            r = runs[k]()
            times[k].append(time.perf_counter() - t0)
            counts[k] = r.summary.count
    mn, mo = statistics.median(times["new"]), statistics.median(times["old"])
    return (name, mo, mn, mn / mo, counts["old"], counts["new"])


def _print(rows: list[tuple[Any, ...]], label: str, width: int, counted: str) -> float:
    """The table of :func:`_row` rows; returns this tree's total time over REV's."""
    print(f"{label:<{width}} {'REV ms':>8} {'this ms':>8} {'ratio':>6}  {counted} REV/this")
    for name, mo, mn, ratio, co, cn in rows:
        print(f"{name:<{width}} {1e3 * mo:8.1f} {1e3 * mn:8.1f} {ratio:6.2f}  {co}/{cn}")
    return sum(r[2] for r in rows) / sum(r[1] for r in rows)


def main(rev: str, rounds: int = 7) -> None:
    import bitrate_etc as new

    old = _import_revision(rev)
    rows = []
    for name in SCENARIOS:
        path = ROOT / "src" / "bitrate_etc" / "examples" / f"{name}.toml"
        old_text = subprocess.run(  # the revision's own file: its schema may differ
            ["git", "-C", str(ROOT), "show", f"{rev}:src/bitrate_etc/examples/{name}.toml"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        exps = {"new": new.load_experiment(path), "old": old.loads_experiment(old_text)}  # type: ignore[attr-defined]
        mods = {"new": new, "old": old}
        designs = {k: _design(mods[k], exps[k]) for k in mods}
        runs = {
            k: (
                lambda m=mods[k], d=designs[k], sim=exps[k].simulation: m.simulate(  # type: ignore[attr-defined]
                    d, horizon=sim.horizon, grid=sim.grid, bits=sim.bits
                )
            )
            for k in mods
        }
        rows.append(_row(name, runs, rounds))
    total = _print(rows, "scenario", 20, "events")
    print(f"all scenarios: this tree takes {total:.2f} x the time of {rev}")


def examples(rev: str, rounds: int = 5) -> None:
    import bitrate_etc as new

    old = _import_revision(rev)
    mods = {"new": new, "old": old}
    rows = []
    files = sorted((ROOT / "examples").glob("*/*.toml"))  # examples/paper is a link
    for path in files:
        rel = path.relative_to(ROOT / "examples")
        if rel.parts[0] in ("sweeps", "network"):
            continue
        text = path.read_text(encoding="utf-8")
        try:
            exps = {k: m.loads_experiment(text) for k, m in mods.items()}  # type: ignore[attr-defined]
            for k, m in mods.items():
                m.simulate(exps[k])  # type: ignore[attr-defined]
        except Exception as exc:  # a file one revision refuses: not comparable
            print(f"skipped {rel}: {type(exc).__name__}")
            continue
        runs = {k: (lambda m=mods[k], e=exps[k]: m.simulate(e)) for k in mods}  # type: ignore[attr-defined]
        rows.append(_row(str(rel), runs, rounds))
    total = _print(rows, "example", 44, "transmissions")
    geo = statistics.geometric_mean([r[3] for r in rows])
    print(f"all examples: this tree takes {total:.2f} x the time of {rev} (geometric mean of")
    print(f"the ratios {geo:.2f})")


def ensemble(rev: str, members: int = 21, rounds: int = 11) -> None:
    """The reproduction's ensemble (its first ``members`` members, every scenario each,
    in this process: ``report.run_ensemble(workers=1)``) by both revisions, interleaved;
    the CPU time per run of each and their ratio."""
    import bitrate_etc.report as new

    old = importlib.import_module(_import_revision(rev).__name__ + ".report")
    mods = {"new": new, "old": old}
    chosen = {k: m.ensemble()[:members] for k, m in mods.items()}  # type: ignore[attr-defined]
    for k, m in mods.items():  # warm: imports, compiled kernels, the revision's caches
        m.run_ensemble(members=chosen[k][:2], workers=1)  # type: ignore[attr-defined]
    times: dict[str, list[float]] = {"new": [], "old": []}
    for i in range(rounds):
        for k in ("new", "old") if i % 2 == 0 else ("old", "new"):
            t0 = time.process_time()
            mods[k].run_ensemble(members=chosen[k], workers=1)  # type: ignore[attr-defined]
            times[k].append(time.process_time() - t0)
    runs = members * len(SCENARIOS)
    mn, mo = statistics.median(times["new"]), statistics.median(times["old"])
    print(f"ensemble of {members} members x {len(SCENARIOS)} scenarios, CPU per run:")
    print(f"  {rev}: {1e3 * mo / runs:.2f} ms, this tree: {1e3 * mn / runs:.2f} ms", end="")
    print(f", ratio {mn / mo:.2f}")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    rev = args[0] if args else "HEAD"
    if "--examples" in sys.argv[1:]:
        examples(rev)
    elif "--ensemble" in sys.argv[1:]:
        ensemble(rev)
    else:
        main(rev)
