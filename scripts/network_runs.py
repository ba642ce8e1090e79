"""Run an experiment N times over the four processes; print one markdown row per run.

The rows of docs/network.md's tables come from this script. A wall-clock run is one sample
of this machine's scheduling, a run with faults one sample of the channel's seed: judge
them over the ensemble, never one run.

    python scripts/network_runs.py examples/network/paper-p12-wall.toml --runs 6 --speed 8
    python scripts/network_runs.py examples/network/paper-p12-wall.toml --clock virtual \
        --loss 0.05 --duplication 0.05 --reorder 0.05 --reorder-delay 0.01 --bit-flips 1e-4

Columns: frames; the lateness a − t_k of the DATA frames at the controller (simulated ms:
mean / median / p95 / max); the latest decision d − t_k; a_k − t_k (the applied delays);
the least plant slack r_k − (the update's arrival at the plant); frames with the guarantee
suspended; the channel's DATA bits against the sum over the result's transmissions of the
frame's bits (payload, packet header, padding, tick, overhead, tag); the monitors; where
the record ends. With faults, then: retransmissions, outages (frames acknowledged after
t_k + T_M or given up on) and their longest recovery time, frames refused by their CRC at
the controller, corrupted copies the controller decoded, the largest disagreement of
encoder and decoder at an acknowledged frame. Rows of the virtual clock have no lateness.
"""

from __future__ import annotations

import argparse
import statistics
import sys

from bitrate_etc.network.emulator import Faults
from bitrate_etc.network.launcher import NetworkRun, run_network


def _ms(x: float) -> str:
    return f"{1e3 * x:.1f}"


def _percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q * (len(s) - 1))))]


def _frame_bits(run: NetworkRun) -> int:
    """The DATA bits the result's transmissions account for, frame by frame."""
    bits = run.bits()
    per_frame = bits["frame_overhead_bits_per_frame"] + bits["tick_bits_per_frame"]
    return sum(per_frame + 4 * len(tx.packet) for tx in run.result.transmissions)  # hex digits


def row(run: NetworkRun) -> str:
    """One markdown row of the run."""
    late = run.lateness()
    res = run.result
    failed = [m.name for m in res.monitors if not m.ok]
    monitors = "all hold" if not failed else ", ".join(failed) + " fail"
    ends = float(res.trajectory.t[-1])
    if late is None:
        return f"| {len(res.transmissions)} | – | – | – | – | – | – | {monitors} | {ends:.3g} |"
    frames = late["frames"]
    lat = [float(f["arrival"]) - float(f["t_k"]) for f in frames]
    decided = [float(f["decided"]) - float(f["t_k"]) for f in frames if "decided" in f]
    applied = [float(f["applied_delay"]) for f in frames if "applied_delay" in f]
    slack = [
        float(f["r_k"]) - float(f["plant_arrival"])
        for f in frames
        if f.get("plant_arrival") is not None
    ]
    channel_bits = run.bits()["data_frame_bits"]
    dup = len(run.channel["data"]) != len(res.transmissions)
    bits = f"{channel_bits} / {_frame_bits(run)}" + (" (retransmissions)" if dup else "")
    lo, hi = min(applied, default=0.0), max(applied, default=0.0)
    applied_s = _ms(hi) if abs(hi - lo) < 5e-7 else f"{_ms(lo)}–{_ms(hi)}"
    return (
        f"| {len(frames)} | {_ms(statistics.mean(lat))} / {_ms(statistics.median(lat))} / "
        f"{_ms(_percentile(lat, 0.95))} / {_ms(max(lat))} | {_ms(max(decided, default=0.0))} "
        f"| {applied_s} | {_ms(min(slack, default=0.0))} | {len(late['guarantee_suspended'])} "
        f"| {bits} | {monitors} | {ends:.3g} |"
    )


def recovery_cells(run: NetworkRun) -> str:
    """The recovery protocol's cells of the row."""
    rec = run.recovery()
    if rec is None:
        return "| – | – | – | – | – |"
    longest = rec["recovery_time_max"]
    crc = rec["controller_refused"].get("FrameCRCError", 0)
    return (
        f"| {rec['retransmissions']} | {len(rec['outages'])}"
        f"{'' if longest is None else f' ({_ms(longest)} ms)'} | {crc} "
        f"| {rec['corrupted_frames_decoded']} | {rec['sync']['max_disagreement']:.3g} |"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment")
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--clock", choices=("wall", "virtual"), default="wall")
    ap.add_argument("--speed", type=float, default=8.0)
    ap.add_argument("--horizon", type=float, default=None)
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--duplication", type=float, default=0.0)
    ap.add_argument("--reorder", type=float, default=0.0)
    ap.add_argument("--reorder-delay", type=float, default=0.0)
    ap.add_argument("--bit-flips", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0, help="the first run's channel seed (+1 per run)")
    args = ap.parse_args(argv)
    faults = Faults(
        loss=args.loss,
        duplication=args.duplication,
        reorder=args.reorder,
        reorder_delay=args.reorder_delay,
        bit_flip_rate=args.bit_flips,
    )
    faulty = faults != Faults()
    head = (
        "| run | frames | a − t_k at the controller mean / median / p95 / max | max decided "
        "| a_k − t_k | least plant slack | suspended | channel DATA bits / the result's "
        "| monitors | ends |"
    )
    rule = "|---:|---:|---|---:|---|---:|---:|---|---|---:|"
    if faulty:
        head += " retransmissions | outages (longest) | CRC refusals | corrupted decoded | sync |"
        rule += "---:|---|---:|---:|---:|"
    print(head)
    print(rule)
    for i in range(args.runs):
        run = run_network(
            args.experiment,
            clock=args.clock,
            speed=args.speed,
            horizon=args.horizon,
            faults=faults if faulty else None,
            channel_seed=args.seed + i,
        )
        cells = row(run) + (recovery_cells(run)[1:] if faulty else "")
        print(f"| {i + 1} " + cells, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
