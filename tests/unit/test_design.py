"""The design calculator: constants, and every assumption broken with a clear message."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc.errors import BitrateEtcError, InfeasibleDesign, InvalidExperiment
from bitrate_etc.paper import scenario_path
from helpers import PAPER_A, PAPER_B, PAPER_K, paper_design

ROOT = Path(__file__).resolve().parents[2]


def base(name: str = "inst-p12") -> be.Experiment:
    return be.load_experiment(scenario_path(name))


def build(exp: be.Experiment) -> be.Design:
    return be.design_from_experiment(exp)


def test_constants_of_lemma_IV1() -> None:
    d = paper_design()
    lmQ, lMP, lmP = 1.0, float(np.linalg.eigvalsh(d.P)[-1]), float(np.linalg.eigvalsh(d.P)[0])
    assert d.beta == pytest.approx(0.8 * lmQ / lMP, rel=1e-14)
    assert pytest.approx(lmQ / lMP - 1.2 * d.beta, rel=1e-14) == d.W
    assert d.w == pytest.approx(lmQ / lMP - d.beta, rel=1e-14)
    assert d.theta == pytest.approx(np.linalg.norm(PAPER_A, 2) + d.beta / 2, rel=1e-14)
    nPBK = np.linalg.norm(d.P @ PAPER_B @ PAPER_K, 2)
    assert d.c == pytest.approx(d.W * math.sqrt(lmP) / (2 * math.sqrt(2) * nPBK), rel=1e-14)
    assert d.c1 == 0 and d.c2 == 0 and d.V0 == 0


def test_P_solves_the_lyapunov_equation_6() -> None:
    d = paper_design()
    res = d.P @ d.Abar + d.Abar.T @ d.P + d.Q
    assert np.max(np.abs(res)) < 1e-12


def test_design_from_objects_and_statespace() -> None:
    import control

    sys = control.ss(PAPER_A, PAPER_B, np.eye(2), np.zeros((2, 1)))
    d = be.build_design(sys, PAPER_K, np.eye(2), x0=[6, -4], beta_fraction=0.8)
    assert d.gamma1 == pytest.approx(paper_design().gamma1, rel=1e-14)


def test_controller_from_poles_and_lqr() -> None:
    d_poles = build(base().with_updates({"controller": {"poles": [-1.0, -2.0]}}))
    np.testing.assert_allclose(d_poles.K, PAPER_K, atol=1e-9)
    d_lqr = build(
        base().with_updates({"controller": {"lqr": {"Q": [[1.0, 0.0], [0.0, 1.0]], "R": [[1.0]]}}})
    )
    assert np.all(np.linalg.eigvals(d_lqr.Abar).real < 0)


def test_design_dict_has_the_issue_keys() -> None:
    keys = paper_design().to_dict()
    for k in (
        "P",
        "beta",
        "W",
        "c",
        "V0",
        "gamma1",
        "T",
        "T_star",
        "T_M",
        "necessary_rate_bps",
        "sufficient_rate_bps",
        "assumptions",
    ):
        assert k in keys
    assert all({"name", "value", "ok"} <= set(a) for a in keys["assumptions"])


def test_delay_T_M_builds_a_constant_delay_channel() -> None:
    d = build(base("delayed-disturbed"))
    assert d.channel.delay(20) == d.T_M
    assert pytest.approx(0.8 * min(d.gamma1, d.T, d.T_star), rel=1e-14) == d.T_M


# ----------------------------------------------------------------- broken assumptions


def expect(exc: type[BitrateEtcError], fn, *patterns: str) -> BitrateEtcError:  # type: ignore[no-untyped-def]
    with pytest.raises(exc) as info:
        fn()
    msg = str(info.value)
    for p in patterns:
        assert re.search(p, msg), f"{p!r} not in {msg!r}"
    return info.value


def test_not_stabilizable() -> None:
    e = expect(
        InfeasibleDesign,
        lambda: be.build_design(
            be.Plant([[1.0, 0.0], [0.0, 2.0]], [[1.0], [0.0]]),
            [[-3.0, 0.0]],
            np.eye(2),
            x0=[1, 1],
            beta_fraction=0.5,
        ),
        r"not stabilizable",
        r"2",
        r"PBH",
    )
    assert e.parameter == "plant"


def test_K_does_not_stabilize() -> None:
    e = expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"controller.K": [[0.0, 0.0]]})),
        r"K does not stabilize",
        r"A \+ BK",
        r"Hurwitz",
        r"2\b|3\b",
    )
    assert e.parameter == "controller.K"


def test_Q_not_positive_definite() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"performance.Q": [[1.0, 0.0], [0.0, -1.0]]})),
        r"performance.Q",
        r"positive definite",
        r"-1",
    )


def test_W_not_positive_15a() -> None:
    e = expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"performance.beta_fraction": 0.9})),
        r"W = ",
        r"\(15a\)",
        r"not positive",
    )
    assert e.rule == "(15a)"  # type: ignore[attr-defined]


def test_V0_too_small_15b() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(base("delayed-disturbed").with_updates({"performance.V0": 1.0})),
        r"V0 = 1",
        r"\(15b\)",
        r"5\.39",
    )


def test_pbar_too_small_for_h_ch_t0() -> None:
    e = expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"channel.pbar": 3})),
        r"`pbar` = 3 is too small",
        r"h_ch\(t0\) = 356\.9",
        r"2\*\*pbar = 8",
        r"Theorem IV.7",
        r"pbar >= 9",
    )
    assert e.parameter == "channel.pbar"


def test_V_x0_above_Vd0() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"performance.Vd0_factor": 0.9})),
        r"V\(x\(t0\)\) = 134\.333",
        r"exceeds V_d\(t0\) = 120\.9",
    )


def test_delay_breaks_assumption_A() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(
            base("delayed-disturbed").with_updates({"channel.delay": 0.01, "channel.T_M": "paper"})
        ),
        r"Delta\(t, pbar\) = 0\.01",
        r"T_M = 0\.00109",
        r"Assumption \(A\)",
    )


def test_T_M_breaks_assumption_A() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(base("delayed-disturbed").with_updates({"channel.T_M": 0.01})),
        r"T_M = 0\.01 breaks Assumption \(A\)",
        r"0\.00136",
    )


def test_rate_limited_channel_assumption_A() -> None:
    exp = base("delayed-sim1").with_updates(
        {"channel.delay": 0.0, "channel.rate_bps": 1000.0, "channel.T_M": 1.1e-3}
    )
    expect(InfeasibleDesign, lambda: build(exp), r"Delta\(t, pbar\) = 0\.04", r"T_M")
    ok = build(exp.with_updates({"channel.rate_bps": 50_000.0}))
    assert ok.channel.delay(20) == pytest.approx(40 / 50_000)


def test_theorem_V4_at_t0_note_1() -> None:
    """Notes, item 1: b̃(T_M, b(t0), ε(t0)) ≤ 1 is checked, with the largest T_M that works."""
    exp = base("delayed-sim1").with_updates({"channel.T_M": "paper"})  # T_M = 0.8 min{...}
    e = expect(
        InfeasibleDesign,
        lambda: build(exp),
        r"btilde\(T_M, b\(t0\), eps\(t0\)\)",
        r"largest T_M that would do is Gamma1\(b\(t0\), eps\(t0\)\) = 0\.00",
    )
    assert e.parameter == "channel.T_M"


def test_T_M_paper_is_section_VI_and_auto_keeps_it_where_feasible() -> None:
    """On the paper's disturbed scenario the paper's rule is feasible: "auto" chooses it."""
    paper = build(base("delayed-disturbed"))
    auto = build(base("delayed-disturbed").with_updates({"channel.T_M": "auto"}))
    assert paper.T_M == auto.T_M == pytest.approx(0.8 * min(paper.gamma1, paper.T, paper.T_star))
    assert paper.T_M_rule.startswith("paper: 0.8 min")
    assert auto.T_M_rule.startswith("auto: the paper's")


def test_T_M_auto_when_the_paper_rule_breaks_btilde_at_t0() -> None:
    """Sim1 (nu = 0): the paper's rule gives T_M = 0.228 s, far above Gamma1(b(t0), eps(t0));
    "auto" takes 0.8 of the largest feasible T_M and every check holds."""
    d = build(base("delayed-sim1").with_updates({"channel.T_M": "auto"}))
    k = d.constants
    t_max = min(
        be.bounds.gamma1(k, d.b0, d.eps0),
        be.bounds.gamma2_tilde(k, d.b0, d.eps0, d.eps0 / 2.0**d.pbar),
        d.gamma1,
        d.T,
        d.T_star,
    )
    assert pytest.approx(0.8 * t_max, rel=1e-14) == d.T_M
    assert 0.8 * min(d.gamma1, d.T, d.T_star) / 100 > d.T_M
    assert all(c.ok for c in d.checks)
    assert d.channel.delay(20) == d.T_M
    assert "largest feasible T_M" in d.T_M_rule and "btilde" in d.T_M_rule
    assert be.bounds.btilde(k, d.T_M, d.b0, d.eps0) <= 1.0


def test_T_M_auto_rises_to_the_channel_delay() -> None:
    """A rate-limited channel slower than 0.8 T_max: T_M = Delta(t, pbar) if that is feasible
    (the tutorial's oscillator: Delta = 7.857 ms, T_max = 8.307 ms)."""
    exp = be.load_experiment(ROOT / "examples" / "tutorial" / "oscillator-delayed.toml")
    d = build(exp.with_updates({"channel.T_M": "auto"}))
    assert pytest.approx(0.001 + 24 / 3500, rel=1e-14) == d.T_M
    assert "the least T_M the channel allows" in d.T_M_rule
    assert all(c.ok for c in d.checks)


def test_T_M_auto_on_random_plants() -> None:
    """30 random stabilizable plants (n = 2..4, LQR gains, pbar = 20, Delta_k = T_M): "auto" is
    feasible on every one; the paper's rule fails on most (b̃(T_M, b(t0), ε(t0)) > 1)."""
    from bitrate_etc.plant import design_gain

    rng = np.random.default_rng(12)
    paper_fails = 0
    for _ in range(30):
        n = int(rng.integers(2, 5))
        plant = be.Plant(rng.standard_normal((n, n)), rng.standard_normal((n, 1)))
        K = design_gain(plant, lqr=(np.eye(n), np.eye(1)))
        kw = dict(x0=rng.uniform(-5, 5, n), beta_fraction=0.8, pbar=20, trigger="delayed")
        d = be.build_design(plant, K, np.eye(n), T_M="auto", **kw)
        d = be.build_design(plant, K, np.eye(n), T_M="auto", channel=be.ConstantDelay(d.T_M), **kw)
        assert all(c.ok for c in d.checks if c.binding)
        try:
            be.build_design(plant, K, np.eye(n), T_M="paper", **kw)
        except InfeasibleDesign as e:
            assert e.parameter == "channel.T_M"
            paper_fails += 1
    assert paper_fails >= 20


def test_instantaneous_theorem_with_delay() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"channel.delay": 0.001})),
        r"assumes instantaneous",
        r"delayed",
    )


def test_delay_T_M_needs_delayed_trigger() -> None:
    expect(
        InvalidExperiment,
        lambda: build(base().with_updates({"channel.delay": "T_M"})),
        r'channel.delay = "T_M"',
        r"delayed",
    )


def test_zero_initial_uncertainty_is_refused() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"initial.xhat0": [6.0, -4.0]})),
        r"d_e\(t0\) = 0",
        r"initial.de0",
    )


def test_x_outside_initial_box() -> None:
    expect(
        InfeasibleDesign,
        lambda: build(base().with_updates({"initial.de0": 1.0, "initial.de0_factor": None})),
        r"exceeds d_e\(t0\) = 1",
    )


def test_non_strict_design_records_failures() -> None:
    d = be.design_from_experiment(base().with_updates({"channel.pbar": 3}), strict=False)
    failed = [c.name for c in d.checks if not c.ok]
    assert failed == ["h_ch_t0"]


def test_errors_are_builtin_subclasses() -> None:
    assert issubclass(InfeasibleDesign, ValueError)
    assert issubclass(InvalidExperiment, ValueError)
    assert issubclass(be.GuaranteeViolated, RuntimeError)


def test_rate_limited_overhead_bits_enter_the_delay_and_the_design() -> None:
    """Δ(p) = latency + (n p + overhead) / rate: a rate too low for the headers is refused."""
    from bitrate_etc.channel import RateLimited

    ch = RateLimited(rate_bps=1000.0, n=2, latency=0.001, overhead_bits=88)
    assert ch.delay(12) == 0.001 + (24 + 88) / 1000.0
    assert ch.to_dict()["overhead_bits"] == 88
    assert "overhead_bits" not in RateLimited(rate_bps=1000.0, n=2).to_dict()
    exp = be.load_experiment(scenario_path("delayed-sim1"))
    fast = exp.with_updates({"channel.delay": 0.0, "channel.rate_bps": 1e5})
    assert be.design_from_experiment(fast).channel.delay(12) == 24 / 1e5
    slow = fast.with_updates({"channel.overhead_bits": 10_000})
    with pytest.raises(be.InfeasibleDesign, match="Delta"):
        be.design_from_experiment(slow)


def _fields(d: be.Design) -> dict[str, object]:
    """Every field of a design as comparable values (arrays by their bytes, the coding
    scheme by its own attributes)."""
    import dataclasses

    def value(v: object) -> object:
        if isinstance(v, np.ndarray):
            return (v.shape, v.tobytes())
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return tuple(value(getattr(v, f.name)) for f in dataclasses.fields(v))
        if isinstance(v, tuple | list):
            return tuple(value(x) for x in v)
        if type(v).__module__.startswith("bitrate_etc") and hasattr(v, "__dict__"):
            return tuple(sorted((k, value(x)) for k, x in vars(v).items()))
        return v

    return {f.name: value(getattr(d, f.name)) for f in dataclasses.fields(d)}


@pytest.mark.parametrize("name", ["inst-p12", "delayed-disturbed", "delayed-sim2"])
def test_plant_parts_give_the_design_built_from_scratch(name: str) -> None:
    """Designs at other x(t0) built with the plant-level part of the first are the designs
    built alone, field by field, and none shares an array with another."""
    from bitrate_etc.calculator import PlantParts

    exp = base(name)
    parts = PlantParts()
    kept = []
    for f in (1.0, 1.3, 0.7, 1.0 + 2**-40):
        moved = exp.with_updates({"initial.x0": [f * v for v in exp.initial.x0]})
        d = be.design_from_experiment(moved, parts=parts)
        assert _fields(d) == _fields(be.design_from_experiment(moved))
        kept.append(d)
    assert len(parts._parts) == 1  # one plant: its part was computed once
    assert not np.shares_memory(kept[0].P, kept[1].P)
    kept[0].P[0, 0] += 1.0  # a user's change to one design stays in it
    assert kept[1].P[0, 0] != kept[0].P[0, 0]


def test_plant_parts_still_check_the_initial_condition_and_key_every_plant_input() -> None:
    """With a kept plant-level part the initial condition's assumptions are checked anew,
    and an input the plant-level quantities read (β, the gain) is a different part."""
    from bitrate_etc.calculator import PlantParts

    parts = PlantParts()
    exp = base()
    be.design_from_experiment(exp, parts=parts)
    with pytest.raises(InfeasibleDesign, match=r"exceeds d_e\(t0\) = 1"):
        be.design_from_experiment(
            exp.with_updates({"initial.de0": 1.0, "initial.de0_factor": None}), parts=parts
        )
    other = exp.with_updates({"performance.beta_fraction": 0.5})
    assert _fields(be.design_from_experiment(other, parts=parts)) == _fields(
        be.design_from_experiment(other)
    )
    assert len(parts._parts) == 2
    delayed = base("delayed-disturbed")
    for trig in ("delayed", "bounded", "finite"):  # one plant's part serves every trigger
        other = delayed
        if trig != "delayed":
            other = delayed.with_updates({"simulation.trigger": trig, "channel.delay": 0.0})
        assert _fields(be.design_from_experiment(other, parts=parts)) == _fields(
            be.design_from_experiment(other)
        )
    assert len(parts._parts) == 3
    with pytest.raises(InfeasibleDesign, match=r"h_ch"):
        be.design_from_experiment(exp.with_updates({"channel.pbar": 3}), parts=parts)
