"""One experiment, one run: every entry point that takes an experiment runs the same loop.

``simulate(exp)`` and ``simulate(design_from_experiment(exp))`` read the same
``[simulation]`` and ``[disturbance]`` tables; the sweep runner, the CLI, ``compare`` and
the network runtime's run spec read them as ``simulate`` does.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import bitrate_etc as be
from bitrate_etc.paper import scenario_path

ROOT = Path(__file__).resolve().parents[2]


def _same_run(a: be.SimulationResult, b: be.SimulationResult) -> None:
    assert a.horizon == b.horizon and a.seed == b.seed and a.policy == b.policy
    assert a.disturbance == b.disturbance and a.title == b.title
    assert a.event_rtol == b.event_rtol and a.sensor_period == b.sensor_period
    assert [t.packet for t in a.transmissions] == [t.packet for t in b.transmissions]
    assert [t.t for t in a.transmissions] == [t.t for t in b.transmissions]
    assert a.trajectory.t.shape == b.trajectory.t.shape


CASES = [
    # (experiment file, updates): a rotating disturbance, a random one with its seed
    # from [simulation], the timing scheme's seeded delays, a bit list, sampled sensing
    ("examples/paper/delayed-disturbed.toml", {"simulation.horizon": 12.0}),
    (
        "examples/paper/inst-p12.toml",
        {
            "disturbance.nu": 0.01,
            "disturbance.signal": "random",
            "simulation.seed": 7,
            "simulation.horizon": 10.0,
            "simulation.grid": 300,
        },
    ),
    ("examples/timing/paper-uniform-1ms.toml", {"simulation.horizon": 10.0}),
    ("examples/paper/inst-p20.toml", {"simulation.bits": "max", "simulation.horizon": 6.0}),
    (
        "examples/paper/inst-p12.toml",
        {"simulation.sensor_period": 0.01, "simulation.horizon": 6.0, "simulation.grid": 200},
    ),
]


@pytest.mark.parametrize(("path", "updates"), CASES)
def test_design_of_an_experiment_runs_the_experiment(path: str, updates: dict) -> None:
    exp = be.load_experiment(ROOT / path).with_updates(updates)
    design = be.design_from_experiment(exp)
    assert design.experiment is exp
    _same_run(be.simulate(exp), be.simulate(design))


def test_the_disturbed_paper_run_keeps_its_disturbance() -> None:
    """The case of the issue: the Design used to drop the rotating disturbance."""
    exp = be.load_experiment(scenario_path("delayed-disturbed"))
    r = be.simulate(be.design_from_experiment(exp))
    assert r.disturbance["kind"] != "zero" and r.horizon == exp.simulation.horizon
    assert r.summary.count == be.simulate(exp).summary.count


def test_overrides_apply_to_a_design_as_to_its_experiment() -> None:
    exp = be.load_experiment(scenario_path("inst-p12"))
    d = be.design_from_experiment(exp)
    _same_run(be.simulate(exp, horizon=5.0, grid=100), be.simulate(d, horizon=5.0, grid=100))


def test_a_built_design_keeps_the_documented_defaults() -> None:
    exp = be.load_experiment(scenario_path("delayed-disturbed"))
    d = be.design_from_experiment(exp)
    import dataclasses

    bare = dataclasses.replace(d, experiment=None)
    r = be.simulate(bare, horizon=3.0, grid=50)
    assert r.disturbance["kind"] == "zero" and r.horizon == 3.0


def test_the_sweep_runner_runs_what_simulate_runs() -> None:
    from bitrate_etc.calculator import PlantParts
    from bitrate_etc.sweep.runner import _one_run

    exp = be.load_experiment(scenario_path("delayed-disturbed")).with_updates(
        {"simulation.horizon": 8.0}
    )
    settings = {"output_grid": exp.simulation.grid, "horizon": 8.0, "keep_transmissions": True}
    parts = PlantParts()
    for i, x0 in enumerate(([6.0, -4.0], [6.3, -3.8])):  # the second from the first's part
        moved = exp.with_updates({"initial.x0": x0})
        tx: dict[str, list] = {k: [] for k in ("run_id", "k", "t", "r", "p", "bits")}
        row = _one_run(moved, {}, 0, settings, tx, f"r{i}", [0.0], parts)
        ref = be.simulate(moved)
        assert row["count"] == ref.summary.count and row["total_bits"] == ref.summary.total_bits
        assert tx["t"] == [t.t for t in ref.transmissions]


def test_the_cli_runs_what_simulate_runs(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from bitrate_etc.cli import main
    from bitrate_etc.experiment import dump_experiment

    path = tmp_path / "e.toml"
    exp = be.load_experiment(scenario_path("delayed-disturbed")).with_updates(
        {"simulation.horizon": 8.0}
    )
    path.write_text(dump_experiment(exp))
    out = tmp_path / "run"
    assert main(["simulate", str(path), "--out", str(out)]) == 0, capsys.readouterr()
    data = json.loads((out / "result.json").read_text())
    ref = be.simulate(exp)
    assert [t["packet"] for t in data["transmissions"]] == [t.packet for t in ref.transmissions]


def test_the_network_run_spec_reads_the_experiment_as_simulate() -> None:
    from bitrate_etc.network.runtime import prepare

    exp = be.load_experiment(scenario_path("delayed-disturbed"))
    spec = prepare(exp)
    r = be.simulate(exp, horizon=2.0, grid=exp.simulation.grid)
    assert spec.horizon == exp.simulation.horizon and spec.grid == exp.simulation.grid
    assert spec.disturbance.describe() == r.disturbance
    assert spec.bits == exp.simulation.bits and spec.event_rtol == r.event_rtol
