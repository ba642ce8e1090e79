"""Whole runs' event times against an exact reference (``tests/exact_loop.py``: the closed
form of the flow and of the bounded trigger's two conditions in 40 digits, mpmath).

``tests/unit/test_events.py`` checks the detector on flows built for it; this checks it on
whole runs: Section VI's instantaneous scenarios and random plants of the campaign's
generator (bounded trigger, hypercube, no disturbance). Every transmission after the first
is judged from the state the run itself reached after the previous reception, so each
event's accuracy is a property of the detector, the same on any machine (the trajectories
part ways after a few events; the accuracy of each event does not):

* never late: neither condition is past its crossing at the event, in exact arithmetic;
* nothing skipped: both conditions are below their crossings on a grid before the event;
* not early beyond the detector's window (``bitrate_etc.events``, "How early"): the event
  is placed once a step of rtol·max(1, |t|) fires or cannot be certified, so either the
  true crossing is within rtol·max(1, |t|) after it, or the condition's exact value there
  is within a few certificate margins (1e-13 of its terms) of the level the trigger fires
  at, 0 for the performance condition and −(CHANNEL_MARGIN + GUARD) of its terms for the
  channel condition (which fires that much early on purpose, with ε inflated by GUARD:
  ``bitrate_etc.conditions``).
"""

from __future__ import annotations

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.coding.quantizer import GUARD
from bitrate_etc.conditions import CHANNEL_MARGIN
from bitrate_etc.paper import scenario_path

mp = pytest.importorskip("mpmath")
exact_loop = pytest.importorskip("exact_loop")

#: the detector's relative margin on the certificate (bitrate_etc.events._SAFETY) times 16
#: (it aims at 4 margins below the level and may stop a few such margins lower)
EARLY_GAP = 16 * 1e-13


def _judge_run(r: be.SimulationResult) -> list[dict]:  # type: ignore[type-arg]
    assert r.success, r.message
    assert r.design.trigger == "bounded" and r.design.quantizer == "hypercube"
    out = []
    for k in range(1, len(r.transmissions)):
        j = exact_loop.judge_event(r, k)
        assert j["late"] <= 0, f"transmission {k} late: exact gap {mp.nstr(j['late'], 5)}"
        assert j["earlier"] < 0, f"a crossing before transmission {k} was skipped"
        assert j["t_star"] is not None and j["early_by"] >= 0
        window = r.event_rtol * max(1.0, abs(float(j["t_star"])))
        level = CHANNEL_MARGIN + GUARD if j["reason"] == "channel" else 0.0
        near = j["late"] >= -(level * 1.01 + EARLY_GAP) * j["terms"]
        assert j["early_by"] <= window or near, (
            f"transmission {k} ({j['reason']}) placed too early: "
            f"{mp.nstr(j['early_by'], 4)} s before the crossing, exact value "
            f"{mp.nstr(j['late'], 4)} for terms of {mp.nstr(j['terms'], 4)}"
        )
        out.append(j)
    return out


@pytest.mark.parametrize(("name", "least"), [("inst-p20", 10), ("inst-p12", 10)])
def test_paper_events_are_never_late(name: str, least: int) -> None:
    r = be.simulate(be.load_experiment(scenario_path(name)))
    judged = _judge_run(r)
    assert len(judged) >= least
    # both triggers judged on pbar = 12 (it sends on the channel trigger too)
    assert name != "inst-p12" or {j["reason"] for j in judged} == {"performance", "channel"}


@pytest.mark.parametrize("seed", [6, 9, 15, 38])
def test_random_plants_events_are_never_late(seed: int) -> None:
    from bitrate_etc.experiment import parse_experiment
    from bitrate_etc.sweep.campaign import _with_trigger, random_experiment

    data = _with_trigger(
        random_experiment(np.random.default_rng(seed)), "bounded", "hypercube", 10.0
    )
    data["disturbance"] = {"nu": 0.0}
    exp = parse_experiment({"title": f"random plant {seed}", **data}, source="<random plant>")
    assert len(_judge_run(be.simulate(exp))) >= 1
