"""Write the random plants of docs/compare.md ("A few random plants") as experiment files.

Run: ``python examples/compare/make_random.py`` (writes ``random-1.toml`` ... ``random-3.toml``
next to this script). Plant i is drawn from ``numpy.random.default_rng(2026 + i)``: n = 2 or
3, A with standard normal entries shifted by 0.5 I and kept only when it has at least one
unstable eigenvalue and min Re σ(A) > -0.2 (so that B(t, t0) of (10) is a valid necessary
bound, Proposition III.2), B standard normal with one input, K from LQR (Q = I, R = 1),
x0 uniform in [-4, 4]^n. The draws are rejected and redrawn until (A, B) is stabilizable and
the design is feasible; the seed of the accepted draw is written in the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import bitrate_etc as be

HERE = Path(__file__).resolve().parent


def _fmt(M: np.ndarray) -> str:
    if M.ndim == 1:
        return "[" + ", ".join(repr(round(float(v), 4)) for v in M) + "]"
    return "[" + ", ".join(_fmt(r) for r in M) + "]"


def draw(i: int) -> str:
    rng = np.random.default_rng(2026 + i)
    for attempt in range(10_000):
        n = int(rng.integers(2, 4))
        A = np.round(rng.standard_normal((n, n)) + 0.5 * np.eye(n), 4)
        B = np.round(rng.standard_normal((n, 1)), 4)
        x0 = np.round(rng.uniform(-4.0, 4.0, n), 4)
        ev = np.linalg.eigvals(A)
        if not (ev.real.max() > 0.1 and ev.real.min() > -0.2):
            continue
        eig = ", ".join(
            f"{z.real:.3f}{z.imag:+.3f}j" if abs(z.imag) > 1e-9 else f"{z.real:.3f}" for z in ev
        )
        seed = 2026 + i
        text = f"""# Issue 6: random plant {i} (default_rng({seed}), draw {attempt}; make_random.py)
# Eigenvalues of A: {eig}.
# bitrate-etc compare runs both quantizers (event- and time-triggered) from this file.
title = "Random plant {i}: n = {n}, eigenvalues {eig}, 100 s"

[plant]
A = {_fmt(A)}
B = {_fmt(B)}

[controller]
lqr = {{ Q = {_fmt(np.eye(n))}, R = [[1.0]] }}

[performance]
Q = {_fmt(np.eye(n))}
beta_fraction = 0.8
a = 1.2
sigma = 0.9
V0 = "auto"
Vd0_factor = 1.1

[channel]
pbar = 20
T_fraction = 0.5
delay = 0.0

[disturbance]
nu = 0.0
signal = "zero"

[initial]
x0 = {_fmt(x0)}
xhat0 = {_fmt(np.zeros(n))}
de0_factor = 2.0

[simulation]
horizon = 100.0
trigger = "bounded"
bits = "minimum"
"""
        try:
            be.design_from_experiment(be.loads_experiment(text))
        except be.BitrateEtcError:
            continue
        return text
    raise RuntimeError(f"no feasible draw for plant {i}")


if __name__ == "__main__":
    for i in (1, 2, 3):
        path = HERE / f"random-{i}.toml"
        path.write_text(draw(i), encoding="utf-8")
        print(path)
