"""The comparison plants shipped in examples/compare/ (docs/compare.md) stay feasible."""

from __future__ import annotations

from pathlib import Path

import pytest

import bitrate_etc as be

FILES = sorted((Path(__file__).resolve().parents[2] / "examples" / "compare").glob("*.toml"))


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_compare_examples_are_feasible_designs(path: Path) -> None:
    exp = be.load_experiment(path)
    d = be.design_from_experiment(exp)
    assert d.trigger == "bounded" and d.pbar == 20


def test_the_random_plants_are_those_the_script_draws() -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_random", FILES[0].parent / "make_random.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for i in (1, 2, 3):
        assert mod.draw(i) == (FILES[0].parent / f"random-{i}.toml").read_text(encoding="utf-8")
