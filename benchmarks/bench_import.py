"""Benchmark of start-up: ``import bitrate_etc``, its first use, ``bitrate-etc --help``.

Each case is a fresh interpreter (``sys.executable -c ...``), interleaved over
``--repeat`` rounds so that load on the machine falls on every case alike; prints the
medians and each case's excess over the bare interpreter (``pass``), beside
``import numpy`` as the yardstick the machine sets.

* ``import bitrate_etc``: the package alone; its public names load at first use (SPEC 1),
  so this reads no numerical module (issue 22's target: 0.3 s);
* ``bitrate_etc.simulate``: the first use, which loads the loop, the design, numpy,
  scipy.linalg and pydantic (scipy.optimize and scipy.integrate wait for the first design
  and the first integrated disturbance);
* ``bitrate-etc --help``: the command line.

Run: ``python benchmarks/bench_import.py [--repeat 7]``
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

CASES: dict[str, list[str]] = {
    "pass": [sys.executable, "-c", "pass"],
    "import numpy": [sys.executable, "-c", "import numpy"],
    "import bitrate_etc": [sys.executable, "-c", "import bitrate_etc"],
    "bitrate_etc.simulate": [sys.executable, "-c", "import bitrate_etc; bitrate_etc.simulate"],
    "bitrate-etc --help": [
        sys.executable,
        "-c",
        'import sys; from bitrate_etc.cli import main; sys.exit(main(["--help"]))',
    ],
}


def _time(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=Path(__file__).parent)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    times: dict[str, list[float]] = {name: [] for name in CASES}
    for cmd in CASES.values():  # warm the file cache once
        _time(cmd)
    for _ in range(args.repeat):
        for name, cmd in CASES.items():
            times[name].append(_time(cmd))
    base = statistics.median(times["pass"])
    print(f"start-up, median of {args.repeat} interleaved rounds (excess over `pass`):")
    for name, ts in times.items():
        m = statistics.median(ts)
        print(f"  {name:<22} {m:6.3f} s   +{m - base:6.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
