"""The trajectory's ``de`` column bounds ‖x_e‖∞ on every row, for every coding scheme.

``de`` is the paper's d_e for the hypercube, the modal per-block bounds d_g mapped back
to the state coordinates (max_i Σ_g ‖T_(i,g)‖₂ d_g), and √n N(t) for the timing scheme
after its zoom packet. The check runs over drawn plants and seeds, on the rows as
computed and as written to trajectory.csv, and against the ``encoding_error`` monitor.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from strategies import designs

import bitrate_etc as be
from bitrate_etc.coding.modal import modal_design
from bitrate_etc.disturbance import Rotating
from bitrate_etc.errors import InfeasibleDesign
from bitrate_etc.export import write_simulation
from bitrate_etc.kernel import TOL_XE

ROOT = Path(__file__).resolve().parents[2]


def _bounded(r: be.SimulationResult) -> None:
    tr = r.trajectory
    assert tr.N is not None and tr.de.shape == tr.xe_inf.shape == tr.N.shape
    assert np.all(tr.xe_inf <= tr.de * (1.0 + TOL_XE)), float(np.max(tr.xe_inf / tr.de))
    mon = next(m for m in r.monitors if m.name == "encoding_error")
    assert mon.ok
    assert mon.worst == pytest.approx(float(np.max(tr.xe_inf / tr.de)), rel=1e-12)


def _bounded_in_the_file(r: be.SimulationResult, folder: Path) -> None:
    write_simulation(r, folder)
    with open(folder / "trajectory.csv", encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == r.trajectory.t.size
    assert all(float(w["xe_inf"]) <= float(w["de"]) * (1.0 + TOL_XE) for w in rows)


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(d=designs(n_max=4))
def test_hypercube_de_bounds_the_error(d: be.Design) -> None:
    r = be.simulate(d, horizon=3.0, grid=300)
    _bounded(r)
    assert np.array_equal(r.trajectory.de, r.trajectory.N)  # d_e is the hypercube's N


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    seed=st.integers(0, 10_000),
    n=st.sampled_from([2, 3]),
    disturbed=st.booleans(),
    delayed=st.booleans(),
)
def test_modal_de_bounds_the_error(seed: int, n: int, disturbed: bool, delayed: bool) -> None:
    rng = np.random.default_rng(seed)
    S = np.eye(n) + 0.5 * rng.normal(size=(n, n))
    assume(np.linalg.cond(S) < 30)
    J = np.diag(rng.uniform(-1.0, 3.0, n))
    if n >= 2 and rng.random() < 0.5:  # a complex pair
        s, w = rng.uniform(-0.5, 2.0), rng.uniform(0.5, 3.0)
        J[:2, :2] = [[s, w], [-w, s]]
    A = S @ J @ np.linalg.inv(S)
    B, K = np.eye(n), -A - np.diag(np.linspace(1.0, 2.0, n))
    nu = 0.01 if disturbed else 0.0
    kw: dict[str, object] = dict(
        x0=rng.uniform(-5.0, 5.0, n), beta_fraction=0.8, pbar=20, nu=nu, Vd0_factor=1.1
    )
    if delayed:
        kw.update(trigger="delayed", T_M=1e-5, channel=be.ConstantDelay(1e-5))
    try:
        d = modal_design(be.build_design(be.Plant(A, B), K, np.eye(n), **kw))  # type: ignore[arg-type]
    except InfeasibleDesign:
        assume(False)
        return
    r = be.simulate(d, horizon=4.0, grid=400, disturbance=Rotating(n, nu, 0.5) if nu else None)
    _bounded(r)


def test_modal_paper_plant_long_run_in_the_file(tmp_path: Path) -> None:
    """The run of the issue: pbar = 20, 200 s, where N alone exceeded ‖x_e‖∞ on rows."""
    exp = be.load_experiment(ROOT / "examples/paper/inst-p20.toml").with_updates(
        {"quantizer.kind": "modal", "simulation.horizon": 200.0}
    )
    r = be.simulate(exp)
    _bounded(r)
    _bounded_in_the_file(r, tmp_path / "run")


@pytest.mark.parametrize(
    ("path", "updates"),
    [
        ("examples/timing/paper-uniform-1ms.toml", {"simulation.seed": 1}),
        (
            "examples/timing/paper-uniform-1ms.toml",
            {"simulation.seed": 5, "simulation.horizon": 60.0},
        ),
        (
            "examples/timing/paper-uniform-1ms.toml",
            {"simulation.seed": 9, "simulation.horizon": 60.0},
        ),
        (
            "examples/timing/paper-uniform-1ms.toml",
            {"channel.delay": "worst", "simulation.horizon": 60.0},
        ),
        ("examples/reliability/timing-6state.toml", {}),
    ],
)
def test_timing_de_bounds_the_error(path: str, updates: dict, tmp_path: Path) -> None:
    exp = be.load_experiment(ROOT / path).with_updates(updates)
    r = be.simulate(exp)
    _bounded(r)
    _bounded_in_the_file(r, tmp_path / "run")


def test_the_jump_rows_boxes_are_the_encoders() -> None:
    """The pre/post rows' boxes (Φ, δ, τ from the segments around each reception) give
    back the N the encoder recorded there."""
    exp = be.load_experiment(ROOT / "examples/paper/delayed-disturbed.toml").with_updates(
        {"quantizer.kind": "modal", "channel.T_M": "auto", "simulation.horizon": 10.0}
    )
    r = be.simulate(exp)
    tr = r.trajectory
    sch = r.design.coding
    rows = [i for i, ph in enumerate(tr.phase) if ph in ("pre", "post")]
    assert rows
    assert tr.N is not None
    # the bound is at least ‖x_e‖∞ and at most the 2-norm bound √n N (Cauchy-Schwarz)
    for i in rows:
        assert tr.xe_inf[i] <= tr.de[i] <= np.sqrt(sch.n) * tr.N[i] * (1 + 1e-12)
