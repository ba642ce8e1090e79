"""Every design the calculator accepts runs to its horizon with its guarantee.

Plants come from the campaign's generator (:func:`bitrate_etc.sweep.campaign.random_experiment`:
n 1..6, real and complex unstable modes, ill-conditioned bases, nearly uncontrollable pairs,
LQR and pole-placement gains, disturbances), each run with every trigger and both quantizers.
For each accepted design: no exception, the horizon reached (or a documented stop), every
monitor holds, and at every transmission p̲_k ≤ p̄ (bounded and delayed triggers).
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import bitrate_etc as be
from bitrate_etc.experiment import parse_experiment
from bitrate_etc.sweep.campaign import QUANTIZERS, TRIGGERS, campaign_runs, random_experiment

#: binary64_range: the common bound's ν-term reaching 2^500 before the finite trigger fires
#: (a plant with ν > 0 and a large ‖A‖₂, seed 13000), or V_d's 2^-900
DOCUMENTED_STOPS = {"wire_format", "transmission_cap", "binary64_range"}


def _check(run: dict) -> None:  # type: ignore[type-arg]
    exp = parse_experiment({"title": "random plant", **run}, source="<random plant>")
    try:
        design = be.design_from_experiment(exp)
    except be.InfeasibleDesign as exc:  # refused with a reason: fine
        assert exc.rule and exc.parameter
        return
    try:  # any other exception fails the test: it is a bug
        r = be.simulate(exp, grid=100)
    except be.InfeasibleDesign as exc:  # refused before the run (T_M below the run's time
        assert exc.rule and exc.parameter  # resolution at its horizon: seeds 239, 13000)
        return
    failed = {m.name for m in r.monitors if not m.ok}
    assert r.status in ("success", "stopped"), r.message
    if r.status == "stopped":
        assert failed <= DOCUMENTED_STOPS, r.message
    else:
        assert r.trajectory.t[-1] == r.horizon
    if design.trigger != "finite":
        if design.quantizer == "hypercube":  # p̲_k and p_k per coordinate
            assert all(tx.p_lower <= design.pbar for tx in r.transmissions)
            assert all(tx.p <= design.pbar for tx in r.transmissions)
        else:  # modal: the fewest bits of an allocation meeting (24)/(29), and those sent
            budget = design.n * design.pbar
            assert all(tx.p_lower <= tx.bits <= budget for tx in r.transmissions)


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.integers(0, 2**32 - 1), st.sampled_from(TRIGGERS), st.sampled_from(QUANTIZERS))
@example(239, "delayed", "hypercube")  # T_M "auto" = 6.7e-16 s: refused by simulate, not a bug
def test_accepted_designs_keep_their_guarantee(seed: int, trigger: str, quantizer: str) -> None:
    from bitrate_etc.sweep.campaign import _with_trigger

    data = random_experiment(np.random.default_rng(seed))
    _check(_with_trigger(data, trigger, quantizer, 20.0))


def test_a_seeded_campaign_is_the_same_every_time() -> None:
    spec = be.sweep.campaign.CampaignSpec(seed=5, plants=2)
    a, b = campaign_runs(spec), campaign_runs(spec)
    assert a == b and len(a) == 2 * len(TRIGGERS) * len(QUANTIZERS)


def test_auto_T_M_is_never_the_reason_a_design_is_refused() -> None:
    """T_M = "auto" chooses a T_M that meets every condition on it, for both quantizers
    (the modal one with its own constants and ε(t0)): over random plants, no design is
    refused for `channel.T_M` (issues 10, 12)."""
    from bitrate_etc.sweep.campaign import _with_trigger

    rng = np.random.default_rng(20261216)
    refused = []
    for _ in range(12):
        data = random_experiment(rng)
        for quantizer in QUANTIZERS:
            run = _with_trigger(data, "delayed", quantizer, 20.0)
            exp = parse_experiment({"title": "auto T_M", **run}, source="<random plant>")
            try:
                be.design_from_experiment(exp)
            except be.InfeasibleDesign as exc:
                if exc.parameter in ("channel.T_M", "channel.delay"):
                    refused.append((quantizer, str(exc)))
    assert not refused, refused
