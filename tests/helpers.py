"""Helpers shared by the test modules (importable as ``helpers``)."""

from __future__ import annotations

import numpy as np

import bitrate_etc as be

PAPER_A = np.array([[1.0, -2.0], [1.0, 4.0]])
PAPER_B = np.array([[0.0], [1.0]])
PAPER_K = np.array([[2.0, -8.0]])


def paper_design(**kw: object) -> be.Design:
    """The Section VI design, with keyword overrides of :func:`build_design`."""
    args: dict[str, object] = dict(x0=[6.0, -4.0], beta_fraction=0.8, pbar=12)
    args.update(kw)
    return be.build_design(be.Plant(PAPER_A, PAPER_B), PAPER_K, np.eye(2), **args)  # type: ignore[arg-type]
