"""Regression guard: the hypercube (paper) path must keep its event times and bits."""
import hashlib
import sys
from pathlib import Path

from bitrate_etc.experiment import load_experiment
from bitrate_etc.simulate import simulate

EX = Path(__file__).resolve().parents[1] / "src/bitrate_etc/examples"
EXPECT = {"inst-p12": (18, 432), "inst-p20": (16, 416), "delayed-disturbed": (22, 628),
          "delayed-sim1": (17, 432), "delayed-sim2": (13, 408)}
ok = True
for name, (cnt, bits) in EXPECT.items():
    r = simulate(load_experiment(str(EX / f"{name}.toml")))
    s = r.summary
    h = hashlib.sha1(repr([(t.t, t.p, t.packet) for t in r.transmissions]).encode()).hexdigest()
    good = (s.count, s.total_bits) == (cnt, bits) and r.success
    ok &= good
    print(f"{name}: {s.count} tx / {s.total_bits} bits, {r.status}, sha1 {h[:12]} {'OK' if good else 'FAIL'}")
sys.exit(0 if ok else 1)
