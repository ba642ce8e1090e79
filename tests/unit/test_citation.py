"""CITATION.cff parses, cites the paper first and carries the package's version."""

from __future__ import annotations

from pathlib import Path

import yaml

from bitrate_etc._version import __version__

ROOT = Path(__file__).resolve().parents[2]


def test_citation_file_parses_and_matches_the_package() -> None:
    data = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert data["cff-version"] == "1.2.0" and data["type"] == "software"
    assert str(data["version"]) == __version__
    assert data["title"].startswith("bitrate-etc")
    paper = data["preferred-citation"]
    assert paper["type"] == "article"
    assert (
        paper["title"] == "Event-Triggered Stabilization of Linear Systems Under Bounded Bit Rates"
    )
    assert [a["family-names"] for a in paper["authors"]] == ["Tallapragada", "Cortés"]
    for key in ("message", "authors", "title"):  # what CFF 1.2.0 requires
        assert data[key]
