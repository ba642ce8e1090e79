"""Regression guard: a change meant to keep the numbers must give a reference revision's exactly.

Runs, with this tree and with a reference source tree (default: ``git archive main``
unpacked in a temporary folder, or the revision given with ``--rev``), and compares
bit for bit (sha1 of the reprs):

* the five Section VI scenarios, with the hypercube and with the modal quantizer;
* the compare examples (``examples/compare``): every row of ``bitrate-etc compare``
  (event- and time-triggered, both quantizers), times and bits;
* the reliability and tutorial examples;
* a seeded random-plant campaign (8 plants x 3 triggers x 2 quantizers, 10 s);

for each run: every event time, p_k and packet, the dense trajectory (t, x, x̂, d_e) and
the design's ``to_dict()``.

Usage: ``python scripts/check_paper_path.py [--rev REV | REF_SRC]``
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
from pathlib import Path
import numpy as np
from bitrate_etc import Design, compare, load_experiment, simulate
from bitrate_etc.paper import scenario_path

def sha(obj):
    return hashlib.sha1(repr(obj).encode()).hexdigest()[:16]

def run(exp):
    try:
        r = simulate(exp)
    except Exception as exc:
        return [type(exc).__name__, str(exc)]
    tr = r.trajectory
    traj = sha([np.asarray(a).tobytes() for a in (tr.t, tr.x, tr.xhat, tr.de)])
    tx = sha([(t.t, t.p, t.packet) for t in r.transmissions])
    return [r.summary.count, r.summary.total_bits, str(r.status), tx, traj,
            sha(json.dumps(r.design.to_dict(), sort_keys=True))]

out = {{}}
root = Path({str(ROOT)!r})
for name in {NAMES!r}:
    exp = load_experiment(scenario_path(name))
    out[name] = run(exp)
    modal = {{"quantizer.kind": "modal"}}
    if exp.simulation.trigger == "delayed":
        modal["channel.T_M"] = "auto"
    out[name + " (modal)"] = run(exp.with_updates(modal))
from bitrate_etc.experiment import parse_experiment
from bitrate_etc.sweep.campaign import CampaignSpec, campaign_runs
for i, data in enumerate(campaign_runs(CampaignSpec(seed=7, plants=8, horizon=10.0))):
    out[f"campaign seed 7 run {{i}}"] = run(parse_experiment(data))
for sub in ("compare", "reliability", "tutorial"):
    for path in sorted((root / "examples" / sub).glob("*.toml")):
        key = sub + "/" + path.stem
        try:
            exp = load_experiment(path)
        except Exception as exc:
            out[key] = [type(exc).__name__, str(exc)]
            continue
        if sub == "compare":
            try:
                c = compare(exp)
            except Exception as exc:
                out[key] = [type(exc).__name__, str(exc)]
                continue
            out[key] = [sha([(row.loop, row.status, row.times, row.bits) for row in c.rows])]
        else:
            out[key] = run(exp)
print(json.dumps(out))
"""


def run(src: Path) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", PROBE],
        env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
    )
    if res.returncode:
        raise SystemExit(res.stderr)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    args = sys.argv[1:]
    rev = "main"
    if args[:1] == ["--rev"]:
        rev = args[1]
        args = args[2:]
    if args:
        ref = run(Path(args[0]))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            arch = subprocess.run(
                ["git", "-C", str(ROOT), "archive", rev, "src"], capture_output=True, check=True
            ).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=arch, check=True)
            ref = run(Path(tmp) / "src")
    mine = run(ROOT / "src")
    ok = True
    for name in mine:
        theirs = ref.get(name)
        same = mine[name] == theirs
        # an example file of a feature the reference does not have: nothing to compare
        new = (
            theirs is not None
            and theirs[:1] == ["InvalidExperiment"]
            and not isinstance(mine[name][0], str)  # this tree ran it: [count, bits, ...]
        )
        ok &= same or new
        verdict = f"== {rev}" if same else f"!= {rev} {theirs}"
        if new:
            verdict = "new (the reference rejects the file)"
        print(f"{name}: {mine[name]} {verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
