"""SimulationResult.to_control(): a run as python-control's TimeResponseData."""

from __future__ import annotations

import os
from pathlib import Path

import control
import numpy as np

import bitrate_etc as be

os.environ.setdefault("MPLBACKEND", "Agg")
ROOT = Path(__file__).resolve().parents[2]


def _run(path: str, **updates: object) -> be.SimulationResult:
    exp = be.load_experiment(ROOT / path).with_updates(
        {"simulation.horizon": 6.0, "simulation.grid": 200, **updates}
    )
    return be.simulate(exp)


def test_the_response_holds_the_run() -> None:
    r = _run("examples/paper/inst-p12.toml")
    resp = r.to_control()
    assert isinstance(resp, control.TimeResponseData)
    tr = r.trajectory
    n = r.design.n
    assert np.array_equal(resp.time, tr.t)
    assert np.array_equal(resp.states[:n].T, tr.x) and np.array_equal(resp.states[n:].T, tr.xhat)
    assert np.array_equal(resp.outputs.T, tr.x)
    assert np.allclose(resp.inputs.reshape(1, -1).T, tr.xhat @ r.design.K.T, rtol=0, atol=0)
    assert resp.state_labels == ["x1", "x2", "xhat1", "xhat2"]
    assert resp.output_labels == ["x1", "x2"] and resp.input_labels == ["u1"]
    assert resp.transmissions == r.transmissions
    assert resp.params["transmissions"] == r.summary.count
    assert resp.params["total_bits"] == r.summary.total_bits


def test_pandas_and_the_plot() -> None:
    r = _run("examples/tutorial/oscillator.toml")
    resp = r.to_control()
    df = resp.to_pandas()
    assert list(df["time"]) == list(r.trajectory.t)
    assert np.array_equal(df["xhat1"].to_numpy(), r.trajectory.xhat[:, 0])
    cplt = control.time_response_plot(resp)
    lines = [ln for row in np.atleast_2d(cplt.lines) for cell in row for ln in cell]
    assert lines  # x1, x2 and u1 were drawn
    import matplotlib.pyplot as plt

    plt.close("all")


def test_a_timing_run() -> None:
    r = _run("examples/timing/paper-uniform-1ms.toml")
    resp = r.to_control()
    m = r.design.K.shape[0]
    assert resp.inputs.reshape(m, -1).shape[1] == r.trajectory.t.size
    assert resp.params["quantizer"] == "timing" and resp.params["seed"] == r.seed
