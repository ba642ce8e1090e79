"""The tutorial (docs/tutorial-size-the-channel.md) says what the tool answers: keep it true."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

TUTORIAL = Path(__file__).resolve().parents[2] / "examples" / "tutorial"
DOC = Path(__file__).resolve().parents[2] / "docs" / "tutorial-size-the-channel.md"


def _variant(tmp_path: Path, name: str, key: str, line: str) -> Path:
    text = (TUTORIAL / f"{name}.toml").read_text()
    pat = re.compile(rf"^{re.escape(key)}\s*=.*$", re.M)
    assert pat.search(text)
    p = tmp_path / f"{name}-{key}.toml"
    p.write_text(pat.sub(line, text, count=1))
    return p


@pytest.mark.parametrize("name", ["oscillator", "oscillator-delayed"])
def test_tutorial_examples_design_and_simulate(cli, name):
    r = cli("design", TUTORIAL / f"{name}.toml", "--json")
    assert r.rc == 0, r.err
    d = json.loads(r.out)
    assert abs(d["necessary_rate_bps"] - 1.64663) < 1e-4
    assert abs(d["sufficient_rate_bps"] - 5.39764) < 1e-4
    r = cli("simulate", TUTORIAL / f"{name}.toml", "--json")
    assert r.rc == 0, r.err
    s = json.loads(r.out)["summary"]
    assert 1.64663 < s["rate_bps"] < 5.39764  # between the necessary and sufficient rates


def test_tutorial_error_messages_are_the_documented_ones(cli, tmp_path):
    doc = DOC.read_text()
    cases = [
        (_variant(tmp_path, "oscillator", "pbar", "pbar = 1"), "pbar >= 8 would do"),
        (
            _variant(tmp_path, "oscillator-delayed", "T_M", "T_M = 0.0085"),
            "the largest T_M that would do is Gamma1(b(t0), eps(t0)) = 0.00830748",
        ),
        (
            _variant(tmp_path, "oscillator-delayed", "rate_bps", "rate_bps = 2000.0"),
            "Delta(t, pbar) = 0.013 s exceeds T_M = 0.008 s",
        ),
    ]
    for path, words in cases:
        r = cli("design", path)
        assert r.rc == 2
        assert words in r.err, r.err
        assert r.err.strip().removeprefix("bitrate-etc: error: ") in doc  # quoted verbatim
