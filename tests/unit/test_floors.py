""".ci/lowest.txt pins exactly the floors pyproject.toml claims, so that .ci/run's second
environment tests the lowest versions a user may install."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REQ = re.compile(r"^([A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*(.*)$")


def _floor(spec: str) -> tuple[str, str] | None:
    m = REQ.match(spec.split(";")[0].strip())
    assert m, spec
    name, _, rest = m.groups()
    ge = re.search(r">=\s*([0-9][0-9A-Za-z.]*)", rest)
    return (name.lower(), ge.group(1)) if ge else None


def _padded(v: str) -> tuple[int, ...]:
    parts = [int(p) for p in v.split(".")]
    return tuple(parts + [0] * (3 - len(parts)))


def test_the_lowest_environment_pins_every_floor() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    specs = list(project["dependencies"])
    specs += [s for s in project["optional-dependencies"]["test"] if not s.startswith("bitrate")]
    floors = dict(f for f in map(_floor, specs) if f is not None)
    pins: dict[str, str] = {}
    for line in (ROOT / ".ci" / "lowest.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = re.sub(r"\[[^\]]*\]", "", line).partition("==")
            pins[name.lower()] = version
    assert set(pins) == set(floors)
    for name, floor in floors.items():
        assert _padded(pins[name]) == _padded(floor), (name, pins[name], floor)
