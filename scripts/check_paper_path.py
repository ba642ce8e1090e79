"""Regression guard: a change meant to keep the paper's results must give main's exactly.

Runs the five Section VI scenarios with this tree and with a reference source tree
(default: `git archive main` unpacked in a temporary folder) and compares every event
time, p_k and packet (sha1 of their repr).

Usage: ``python scripts/check_paper_path.py [REF_SRC]``
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAMES = ["inst-p12", "inst-p20", "delayed-disturbed", "delayed-sim1", "delayed-sim2"]
PROBE = f"""
import hashlib, json, sys
from bitrate_etc.experiment import load_experiment
from bitrate_etc.paper import scenario_path
from bitrate_etc.simulate import simulate
out = {{}}
for name in {NAMES!r}:
    r = simulate(load_experiment(scenario_path(name)))
    h = hashlib.sha1(repr([(t.t, t.p, t.packet) for t in r.transmissions]).encode()).hexdigest()
    out[name] = [r.summary.count, r.summary.total_bits, str(r.status), h]
print(json.dumps(out))
"""


def run(src: Path) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", PROBE],
        env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    if len(sys.argv) > 1:
        ref_src = Path(sys.argv[1])
        ref = run(ref_src)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            arch = subprocess.run(
                ["git", "-C", str(ROOT), "archive", "main", "src"], capture_output=True, check=True
            ).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=arch, check=True)
            ref = run(Path(tmp) / "src")
    mine = run(ROOT / "src")
    ok = True
    for name in NAMES:
        same = mine[name] == ref[name]
        ok &= same
        c, b, st, h = mine[name]
        verdict = "== main" if same else "!= main " + str(ref[name])
        print(f"{name}: {c} tx / {b} bits, {st}, sha1 {h[:12]} {verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
