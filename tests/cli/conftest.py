"""Shared fixtures of the CLI tests: run ``bitrate-etc`` in-process and capture its output."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

EXAMPLES = Path(__file__).resolve().parents[2] / "src" / "bitrate_etc" / "examples"


@dataclass
class Run:
    rc: int
    out: str
    err: str


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., Run]:
    """``cli("design", path, "--json")`` -> Run(rc, stdout, stderr)."""
    from bitrate_etc.cli import main

    def run(*args: str) -> Run:
        capsys.readouterr()
        rc = main([str(a) for a in args])
        cap = capsys.readouterr()
        return Run(rc, cap.out, cap.err)

    return run


@pytest.fixture
def example() -> Callable[[str], Path]:
    return lambda name: EXAMPLES / f"{name}.toml"
