"""How much do the paper's statistics depend on where, within its tolerance, an event sits?

Run: ``python benchmarks/sensitivity.py``. Each row re-runs the Section VI scenarios with the
event detector's time tolerance set to ``rtol`` (every event then sits at another point of the
same [t* - rtol max(1, t), t*] window before its true crossing) and prints the statistics the paper
publishes. All rows are correct simulations of the same loop; their spread is the
trajectory sensitivity that quantization creates (docs/numerics.md).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# the compiled kernels as a benchmark measures them: compiled here where numba's cache
# lacks them, not left to a background compilation (bitrate_etc._numba)
os.environ.setdefault("BITRATE_ETC_JIT", "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import bitrate_etc as be
from bitrate_etc.paper import scenario_path


def main() -> None:
    exps = {
        n: be.load_experiment(scenario_path(n))
        for n in ("inst-p12", "inst-p20", "delayed-disturbed")
    }
    print(
        "| event rtol | pbar 12: count, p_k = 12, bits | pbar 20: count, max p_k, bits "
        "| delayed: count, bits |"
    )
    print("|---|---|---|---|")
    for rtol in (1e-10, 3e-11, 1e-11, 3e-12, 1e-12, 3e-13, 1e-13, 3e-14, 2e-14, 1e-14):
        r = {n: be.simulate(e, event_rtol=rtol) for n, e in exps.items()}
        p12 = [t.p for t in r["inst-p12"].transmissions]
        p20 = [t.p for t in r["inst-p20"].transmissions]
        print(
            f"| {rtol:g} | {len(p12)}, {sum(p == 12 for p in p12)}, "
            f"{r['inst-p12'].summary.total_bits} | {len(p20)}, {max(p20)}, "
            f"{r['inst-p20'].summary.total_bits} | {r['delayed-disturbed'].summary.count}, "
            f"{r['delayed-disturbed'].summary.total_bits} |"
        )


if __name__ == "__main__":
    main()
