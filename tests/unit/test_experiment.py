"""Experiment files: schema, locations of errors, round trips."""

from __future__ import annotations

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.errors import InvalidExperiment
from bitrate_etc.experiment import dump_experiment, loads_experiment
from bitrate_etc.paper import SCENARIOS, scenario_path, scenario_text

MINIMAL = """
[plant]
A = [[1.0, -2.0], [1.0, 4.0]]
B = [[0.0], [1.0]]
[controller]
K = [[2.0, -8.0]]
[performance]
Q = [[1.0, 0.0], [0.0, 1.0]]
beta_fraction = 0.8
[initial]
x0 = [6.0, -4.0]
"""


def test_minimal_file_uses_the_paper_defaults() -> None:
    exp = loads_experiment(MINIMAL)
    d = be.design_from_experiment(exp)
    assert d.Vd0 == pytest.approx(1.1 * d.V(d.x0))
    assert d.de0 == 12.0
    assert pytest.approx(0.5 * d.gamma1) == d.T
    assert exp.simulation.trigger == "bounded" and exp.channel.pbar == 12


@pytest.mark.parametrize("s", [s.name for s in SCENARIOS])
def test_shipped_scenarios_round_trip(s: str) -> None:
    exp = be.load_experiment(scenario_path(s))
    again = loads_experiment(dump_experiment(exp))
    assert again == exp
    assert "title" in scenario_text(s)


@pytest.mark.parametrize(
    "text,where",
    [
        (MINIMAL + "[plant2]\nA = 1\n", "plant2"),
        (MINIMAL.replace("[plant]\n", "[plant]\nC = [[1.0]]\n"), "plant.C"),
        (MINIMAL + '[simulation]\ntrigger = "sometimes"\n', "simulation.trigger"),
        (MINIMAL + "[channel]\npbar = 0\n", "channel.pbar"),
        (MINIMAL.replace("beta_fraction = 0.8", "beta_fraction = 0.8\nbeta = 0.2"), "beta"),
        (MINIMAL.replace("x0 = [6.0, -4.0]", "x0 = [6.0, nan]"), "initial.x0[1]"),
        (MINIMAL.replace("x0 = [6.0, -4.0]", "x0 = [6.0, inf]"), "initial.x0"),
        (MINIMAL.replace("[controller]\nK = [[2.0, -8.0]]", "[controller]"), "controller"),
        (MINIMAL + "[performance2]\n", "performance2"),
        ("x = [", "not valid TOML"),
    ],
)
def test_errors_name_their_location(text: str, where: str) -> None:
    with pytest.raises(InvalidExperiment) as info:
        loads_experiment(text, source="exp.toml")
    assert where in str(info.value)
    assert str(info.value).startswith("exp.toml")


def test_wrong_shape_names_the_key() -> None:
    exp = loads_experiment(MINIMAL.replace("K = [[2.0, -8.0]]", "K = [[2.0, -8.0, 1.0]]"))
    with pytest.raises(InvalidExperiment, match=r"controller.K.*1x3.*1x2"):
        be.design_from_experiment(exp)


def test_negative_horizon_is_refused() -> None:
    exp = loads_experiment(MINIMAL + "[simulation]\nhorizon = -1.0\n")
    with pytest.raises(InvalidExperiment, match=r"simulation.horizon.*-1"):
        be.simulate(exp)


def test_with_updates_validates() -> None:
    exp = loads_experiment(MINIMAL)
    assert exp.with_updates({"channel.pbar": 20}).channel.pbar == 20
    with pytest.raises(InvalidExperiment, match="unknown key"):
        exp.with_updates({"channel.bogus": 1})


def test_missing_file() -> None:
    with pytest.raises(InvalidExperiment, match="no such file"):
        be.load_experiment("/nonexistent/exp.toml")


def test_poles_mix_real_numbers_and_complex_pairs() -> None:
    """A real pole is a number beside [re, im] pairs (the issue's 3-state example)."""
    text = """
[plant]
A = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -2.0, 0.5]]
B = [[0.0], [0.0], [1.0]]
[controller]
poles = [-1.0, [-1.5, 1.5], [-1.5, -1.5]]
[performance]
Q = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
beta_fraction = 0.8
[initial]
x0 = [1.0, -0.5, 0.2]
"""
    d = be.design_from_experiment(loads_experiment(text))
    eig = sorted(np.linalg.eigvals(d.Abar), key=lambda z: (z.real, z.imag))
    np.testing.assert_allclose(eig, [-1.5 - 1.5j, -1.5 + 1.5j, -1.0], atol=1e-9)


@pytest.mark.parametrize(
    ("line", "words"),
    [
        ('pbar = "12"', ["channel.pbar", "without quotes"]),
        ("pbar = 12.0", ["channel.pbar", "integer"]),
        ("pbar = true", ["channel.pbar"]),
        ('T = "0.1"', ["channel.T", "without quotes"]),
    ],
)
def test_numbers_are_strict(line: str, words: list[str]) -> None:
    with pytest.raises(InvalidExperiment) as info:
        loads_experiment(MINIMAL + f"[channel]\n{line}\n")
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize(
    "updates",
    [
        {"quantizer.kind": "nope"},
        {
            "quantizer.kind": "nope",
            "simulation.trigger": "threshold",
            "channel.delay": "uniform",
            "channel.delay_bound": 0.001,
        },
    ],
)
def test_an_unknown_scheme_is_refused_where_the_design_is_built(updates: dict) -> None:  # type: ignore[type-arg]
    """The schema sits below the schemes' registry: a file naming no registered scheme
    loads, and building its design refuses it naming ``quantizer.kind`` (on the paper's
    path and on the threshold schemes' path alike, from one check: schemes.entry)."""
    exp = be.load_experiment(scenario_path("inst-p12")).with_updates(updates)
    with pytest.raises(InvalidExperiment, match=r"`quantizer.kind` = 'nope' is not a coding") as e:
        be.design_from_experiment(exp)
    assert e.value.parameter == "quantizer.kind"
