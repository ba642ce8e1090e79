"""Speed and accuracy of ``simulate`` against a competent ``solve_ivp`` implementation.

Run: ``python benchmarks/bench_simulate.py`` (not a test; takes about a minute).

The baseline integrates the same closed loop of the paper's pbar = 12 scenario
(Theorem IV.7) with ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-9, atol 1e-12) and
terminal event functions in closed form: b(t) − 1 with V_d of (7), and
h_ch(t) / 2^p̄ − 1 with d_e(t) = ‖e^{A(t − t_k)}‖∞ d_e(t_k) (12a) evaluated by
``scipy.linalg.expm``. After each event it quantizes with the same hypercube quantizer
and restarts. Both run in this process, from the same Design (``simulate(design, ...)``; the
time of ``simulate(experiment)``, which also builds the design, is printed beside); the
ratio of their medians is reported.

The channel event is written as ε − 2^p̄ ρ_T(b) (as bitrate-etc does): written as
h_ch / 2^p̄ − 1 it changes sign a second time where ρ_T(b) crosses zero, and solve_ivp,
which only compares signs at step ends, then misses the first transmission entirely.

Accuracy, against an exact reference (``tests/exact_loop.py``: the closed-form flow and the
bounded trigger's two conditions in 40 digits, mpmath), not against another ODE solver:
every event of ``simulate`` is judged from the state its run reached after the previous
reception (never late: the exact value of the conditions at the event; how early: t* − t_k);
the first event, which both methods reach from the same x(t0), is compared for both.
Quantization makes later event times sensitive to the tiniest perturbation (an error of
1e-10 in one event grows by orders of magnitude per event), so later events of the two runs
are not compared with each other.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from threadpoolctl import threadpool_limits

# the compiled kernels as a benchmark measures them: compiled here where numba's cache
# lacks them, not left to a background compilation (bitrate_etc._numba)
os.environ.setdefault("BITRATE_ETC_JIT", "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # exact_loop

import bitrate_etc as be
from bitrate_etc.bounds import pk_lower, post_condition, rho_T
from bitrate_etc.coding import HypercubeScheme
from bitrate_etc.paper import scenario_path


def solve_ivp_loop(
    d: be.Design, horizon: float, *, method: str = "RK45", rtol: float = 1e-9, atol: float = 1e-12
) -> list[float]:
    """The pbar = 12 loop with solve_ivp and event functions; returns the event times."""
    n = d.n
    A, BK, Abar, P = d.A, d.B @ d.K, d.Abar, d.P
    k = d.constants
    Q = HypercubeScheme(d.A, d.nu)
    two_p = 2.0**d.pbar
    M = np.block([[A, BK], [np.zeros((n, n)), Abar]])

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        return M @ y

    t, y = d.t0, np.concatenate([d.x0, d.xhat0])
    de_k, t_k = d.de0, d.t0
    times: list[float] = []

    # closed-form e^{Aτ} = V e^{Λτ} V^{-1}, factored once (A is diagonalizable here)
    lam, Vec = np.linalg.eig(A)
    Vinv = np.linalg.inv(Vec)
    if np.linalg.cond(Vec) > 1e8:
        raise ValueError("the baseline needs a diagonalizable A")

    def eAt(tau: float) -> np.ndarray:
        return ((Vec * np.exp(lam * tau)) @ Vinv).real

    def de(tt: float) -> float:
        return float(np.abs(eAt(tt - t_k)).sum(axis=1).max()) * de_k

    def perf(tt: float, yy: np.ndarray) -> float:
        x = yy[:n]
        return float(x @ P @ x) / d.Vd(tt) - 1.0

    def chan(tt: float, yy: np.ndarray) -> float:
        # (23) as eps - 2^pbar rho_T(b) >= 0: the ratio h_ch / 2^pbar - 1 changes sign again
        # where rho_T(b) crosses 0 (b > 1 + 1/c3), so within one step its crossing can
        # cancel out and be missed by solve_ivp's end-of-step sign test
        x = yy[:n]
        b = float(x @ P @ x) / d.Vd(tt)
        eps = de(tt) / (d.c * math.sqrt(d.Vd(tt)))
        return (eps - two_p * rho_T(k, b)) / two_p

    for ev in (perf, chan):
        ev.terminal = True  # type: ignore[attr-defined]
        ev.direction = 1.0  # type: ignore[attr-defined]
    while t < horizon:
        sol = solve_ivp(
            rhs, (t, horizon), y, method=method, rtol=rtol, atol=atol, events=(perf, chan)
        )
        if sol.status != 1:
            break
        te = min(e[0] for e in sol.t_events if len(e))
        ye = (
            sol.y_events[0][0]
            if len(sol.t_events[0]) and sol.t_events[0][0] == te
            else (sol.y_events[1][0])
        )
        x, xhat = ye[:n], ye[n:]
        b = float(x @ P @ x) / d.Vd(te)
        de_minus = de(te)
        eps = de_minus / (d.c * math.sqrt(d.Vd(te)))
        p_low = pk_lower(post_condition(k, "bounded"), b, eps)
        p = d.pbar if p_low is None else min(d.pbar, max(1, p_low))
        alloc = (p,) * n
        xq = Q.decode(Q.encode(x - xhat, de_minus, alloc).indices, xhat, de_minus, alloc)
        times.append(te)
        t_k, de_k = te, math.ldexp(de_minus, -p)
        # restart just after the event, as event-driven integrators must
        t, y = te, np.concatenate([x, xq])
    return times


def median_time(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    exp = be.load_experiment(scenario_path("inst-p12"))
    d = be.design_from_experiment(exp)
    horizon = exp.simulation.horizon
    bits = exp.simulation.bits

    def ours_run() -> be.SimulationResult:
        # the same inputs as the baseline: the design in hand (zero disturbance, the
        # experiment's bit policy); the full run from the experiment file is timed apart
        return be.simulate(d, horizon=horizon, bits=bits)

    be.simulate(exp)  # warm caches of imports
    ours = ours_run()
    full = be.simulate(exp)
    if [tx.payload for tx in full.transmissions] != [tx.payload for tx in ours.transmissions]:
        raise RuntimeError("simulate(design) and simulate(experiment) disagree")
    base = solve_ivp_loop(d, horizon)
    with threadpool_limits(limits=1, user_api="blas"):  # both single-threaded: tiny matrices
        # interleaved rounds, so that a burst of load on a shared machine hits all three
        ours_ts, base_ts, full_ts = [], [], []
        for _ in range(7):
            ours_ts.append(median_time(ours_run, 3))
            base_ts.append(median_time(lambda: solve_ivp_loop(d, horizon), 1))
            full_ts.append(median_time(lambda: be.simulate(exp), 3))
        t_ours, t_base = statistics.median(ours_ts), statistics.median(base_ts)
        t_full = statistics.median(full_ts)
        ratios = sorted(b / o for o, b in zip(ours_ts, base_ts, strict=True))
    import mpmath as mp

    from exact_loop import judge_event

    judged = [judge_event(ours, k) for k in range(1, len(ours.transmissions))]
    worst_late = max(j["late"] for j in judged)  # <= 0: never late
    early = [float(j["early_by"]) for j in judged if j["early_by"] is not None]
    # the first triggered event (transmission 1: transmission 0 is the one at t0), which
    # both methods reach from the same state after t0
    t1_star = judged[0]["t_star"]
    t1_ours, t1_base = ours.times()[1], base[1]
    print(f"pbar = 12 scenario, horizon {horizon} s")
    print(
        f"  simulate(design) (exact flow, certified events): {t_ours * 1e3:8.1f} ms, "
        f"{ours.summary.count} transmissions"
    )
    print(
        f"  solve_ivp RK45 rtol 1e-9 with events:            {t_base * 1e3:8.1f} ms, "
        f"{len(base)} transmissions"
    )
    print(f"  speed ratio (solve_ivp / simulate):              {t_base / t_ours:8.1f}x")
    print(
        f"  simulate(experiment), building the design too:   {t_full * 1e3:8.1f} ms "
        f"({t_base / t_full:.1f}x)"
    )
    print(f"  per-round ratios (7 interleaved rounds):  {', '.join(f'{r:.1f}' for r in ratios)}")
    print(
        f"  first event, t_1 - t_1* (t_1* exact, 40 digits, {mp.nstr(t1_star, 17)} s): "
        f"simulate {mp.nstr(mp.mpf(t1_ours) - t1_star, 3)} s, "
        f"solve_ivp {mp.nstr(mp.mpf(t1_base) - t1_star, 3)} s"
    )
    print(
        f"  every event of simulate ({len(judged)}), from its own state: the conditions' "
        f"largest exact value at an event {mp.nstr(worst_late, 3)} (<= 0: never late); "
        f"t* - t_k median {statistics.median(early):.1e} s, max {max(early):.1e} s "
        "(the channel trigger fires CHANNEL_MARGIN early on purpose)"
    )
    k = next(
        (i for i, (a, b) in enumerate(zip(ours.times(), base, strict=False)) if abs(a - b) > 1e-3),
        None,
    )
    print(f"  the two runs part ways (>1 ms) at transmission {None if k is None else k + 1}")


if __name__ == "__main__":
    main()
