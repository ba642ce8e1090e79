"""The compiled refinement (bitrate_etc.jit) against its reference (events._refine): the
same runs bit for bit, on every example the batched detector serves and on random plants,
with the hand-backs to the reference exercised."""

from __future__ import annotations

import collections
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import bitrate_etc as be
from bitrate_etc import jit
from bitrate_etc.experiment import parse_experiment
from bitrate_etc.paper import scenario_path
from bitrate_etc.sweep.campaign import CampaignSpec, campaign_runs

ROOT = Path(__file__).resolve().parents[2]
#: the examples of a refusal (nothing to run; tests/regression/test_held_out_plants.py)
REFUSALS = {"timing-precision-3state.toml", "unreachable-zero-7state.toml"}
EXAMPLES = sorted(
    p
    for folder in ("paper", "compare", "reliability", "tutorial")
    for p in (ROOT / "examples" / folder).glob("*.toml")
    if p.name not in REFUSALS
)


def _fingerprint(res: be.SimulationResult) -> tuple[Any, ...]:
    return (
        [(t.t, t.bits, t.payload) for t in res.transmissions],
        res.trajectory.x.tobytes(),
        res.summary.steps,
        str(res.status),
        [(m.name, m.ok, m.worst) for m in res.monitors],
    )


@pytest.fixture
def calls(monkeypatch: pytest.MonkeyPatch) -> collections.Counter[str]:
    """How the compiled refinement's calls ended (``found`` or why it handed back)."""
    out: collections.Counter[str] = collections.Counter()
    real = jit.refine

    def counted(*args: Any, **kwargs: Any) -> jit.Refined:
        r = real(*args, **kwargs)
        out["found" if r.found else str(r.handed)] += 1
        return r

    monkeypatch.setattr(jit, "refine", counted)
    return out


def _both(monkeypatch: pytest.MonkeyPatch, run: Any) -> tuple[Any, Any]:
    monkeypatch.setenv("BITRATE_ETC_JIT", "0")
    reference = run()
    monkeypatch.setenv("BITRATE_ETC_JIT", "1")
    return reference, run()


def test_the_switch() -> None:
    assert jit.enabled()  # numba is a dependency, and its products are numpy's here


def test_the_kernels_are_not_used_where_the_blas_products_differ(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A BLAS whose products are not numpy's (one ulp on one entry) makes the probe refuse
    the kernels: they would no longer be the reference's arithmetic."""
    from bitrate_etc import _jit_kernels as K

    real = K.product
    assert jit.blas_agrees.__wrapped__()

    def off_by_one_ulp(A: Any, B: Any) -> Any:
        out = np.array(real(A, B), dtype=float, ndmin=1)
        out.flat[-1] = np.nextafter(out.flat[-1], np.inf)
        return out.reshape(np.shape(real(A, B)))

    monkeypatch.setattr(K, "product", off_by_one_ulp)
    assert not jit.blas_agrees.__wrapped__()
    monkeypatch.setattr(jit, "blas_agrees", lambda: False)
    assert not jit.enabled()


def test_the_switch_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BITRATE_ETC_JIT", "0")
    assert not jit.enabled()
    exp = be.load_experiment(ROOT / "examples" / "paper" / "inst-p12.toml")
    from bitrate_etc.build import design_from_experiment
    from bitrate_etc.disturbance import ZeroDisturbance
    from bitrate_etc.flow import LinearFlow

    flow = LinearFlow(design_from_experiment(exp), ZeroDisturbance(2))
    assert jit.data(flow) is None and flow.compiled == jit.UNUSED


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_every_example_is_the_reference_bit_for_bit(
    path: Path, monkeypatch: pytest.MonkeyPatch, calls: collections.Counter[str]
) -> None:
    exp = be.load_experiment(path)
    reference, compiled = _both(monkeypatch, lambda: _fingerprint(be.simulate(exp)))
    assert compiled == reference


def test_the_examples_use_it_and_hand_back(
    monkeypatch: pytest.MonkeyPatch, calls: collections.Counter[str]
) -> None:
    """The compiled loop finds events, and hands steps beyond its Taylor polynomial and
    steps its first bound refuses to the reference, then resumes (each kind is seen)."""
    for name in ("paper/inst-p12", "paper/delayed-disturbed", "reliability/finite-late-3state"):
        be.simulate(be.load_experiment(ROOT / "examples" / f"{name}.toml"))
    assert calls["found"] > 0 and calls["refused"] > 0 and calls["expm"] > 0, calls


def test_random_plants_are_the_reference_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch, calls: collections.Counter[str]
) -> None:
    runs = campaign_runs(CampaignSpec(seed=2061, plants=12, horizon=6.0, families="wide"))

    def all_runs() -> list[Any]:
        out: list[Any] = []
        for i, run in enumerate(runs):
            try:
                res = be.simulate(parse_experiment({"title": "jit", **run}), seed=i)
            except be.BitrateEtcError as exc:
                out.append(type(exc).__name__)
                continue
            out.append(_fingerprint(res))
        return out

    reference, compiled = _both(monkeypatch, all_runs)
    assert compiled == reference
    assert calls["found"] > 10, calls


_FIELDS = ("t", "V", "dV", "d2V", "d3V", "z2", "Phi_inf", "Vd", "de", "imax", "Vr", "w2")


def _reference_point(flow: Any, *args: Any) -> Any:
    kept = flow.compiled
    flow.compiled = jit.UNUSED
    try:
        return flow.point(*args)
    finally:
        flow.compiled = kept


def _same_point(p: Any, q: Any) -> None:
    for f in _FIELDS:
        assert getattr(p, f) == getattr(q, f), f
    assert np.array_equal(p.z, q.z) and np.array_equal(p.Phi, q.Phi)


def test_the_compiled_point_is_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """LinearFlow.point compiled, against the reference, at every point a run evaluates
    after the flow is packed (the receptions' points, with Φ a view of e^{Aτ} on the
    delayed channel) and at random states of a disturbed flow."""
    from bitrate_etc.flow import LinearFlow

    seen = 0
    real = LinearFlow.point

    def check(flow: Any, *args: Any) -> Any:
        nonlocal seen
        p = real(flow, *args)
        if jit.data(flow) is not None:
            _same_point(p, _reference_point(flow, *args))
            seen += 1
        return p

    monkeypatch.setattr(LinearFlow, "point", check)
    be.simulate(be.load_experiment(ROOT / "examples" / "paper" / "delayed-disturbed.toml"))
    assert seen > 20
    monkeypatch.setattr(LinearFlow, "point", real)
    from bitrate_etc.build import design_from_experiment
    from bitrate_etc.disturbance import Rotating

    d = design_from_experiment(
        be.load_experiment(ROOT / "examples" / "paper" / "delayed-disturbed.toml")
    )
    flow = LinearFlow(d, Rotating(2, 0.01, 1.0))
    assert jit.data(flow) is not None
    rng = np.random.default_rng(5)
    for _ in range(200):
        z = rng.normal(size=flow.N) * 10.0 ** rng.uniform(-6, 6)
        E = flow.expm(float(rng.uniform(0.0, 2.0)))
        Phi = E[2:4, 2:4]  # a view, as flow.eA gives
        t = float(rng.uniform(0.0, 40.0))
        _same_point(
            flow.point(t, z, Phi, 0.3, t - 0.5), _reference_point(flow, t, z, Phi, 0.3, t - 0.5)
        )


def test_the_point_fields_are_the_flows(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled loop's certified points are LinearFlow.point's, field for field."""
    from bitrate_etc import events

    seen: list[tuple[Any, Any]] = []
    real = events._refine

    def check(flow: Any, conds: Any, co: Any, a: Any, b: Any, vb: Any, delta: float,
              t_ref: float, rtol: float) -> Any:  # fmt: skip
        out = real(flow, conds, co, a, b, vb, delta, t_ref, rtol)
        p = out[1]
        if p is not a:
            seen.append((p, _reference_point(flow, p.t, p.z, p.Phi, delta, t_ref)))
        return out

    monkeypatch.setattr(events, "_refine", check)
    be.simulate(be.load_experiment(ROOT / "examples" / "paper" / "delayed-disturbed.toml"))
    assert len(seen) > 5
    for p, q in seen:
        _same_point(p, q)


def _reference_bounds(flow: Any, co: Any, B: Any, delta: float) -> Any:
    from bitrate_etc import events

    kept = flow.compiled
    flow.compiled = jit.UNUSED
    try:
        return events._batch_bounds(flow, co, B, B.h, delta)
    finally:
        flow.compiled = kept


def _same(x: Any, y: Any) -> bool:
    return all(np.array_equal(a, b, equal_nan=True) for a, b in zip(x, y, strict=True))


def test_the_batch_bounds_are_the_reference_on_every_batch(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Every batch of a few runs (both shapes: equal steps, and a tail of doubled ones),
    and the same batches with a box beyond binary64 (d_e = inf: the NaN terms the
    reference refuses): max g and every condition's bound, value for value."""
    import dataclasses

    from bitrate_etc import events

    seen: list[int] = []
    real = events._batch_bounds

    def check(flow: Any, co: Any, B: Any, h: Any, delta: float, blocks: bool = False) -> Any:
        out = real(flow, co, B, h, delta, blocks)
        if not blocks and jit.data(flow) is not None:
            assert _same(out, _reference_bounds(flow, co, B, delta))
            far = np.arange(len(B.de)) > 2
            broken = dataclasses.replace(
                B, de=np.where(far, np.inf, B.de), Phi_inf=np.where(far, np.inf, B.Phi_inf)
            )
            fd = jit.data(flow)
            compiled = jit.batch_bounds(fd, co.rows, broken, delta, flow.design.V0, events._SAFETY)
            assert _same(compiled, _reference_bounds(flow, co, broken, delta))
            assert not (compiled[1][:, 2:] < 0.0).any()  # refused, NaN or not
            seen.append(int(np.ndim(B.h) == 0))  # equal steps, or a tail
        return out

    monkeypatch.setattr(events, "_batch_bounds", check)
    for name in ("paper/delayed-disturbed", "compare/real-3", "reliability/finite-late-3state"):
        be.simulate(be.load_experiment(ROOT / "examples" / f"{name}.toml"))
    assert seen.count(1) >= 3 and seen.count(0) >= 10, seen


def test_the_batch_rows_are_the_reference_on_every_batch(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every batch of runs with and without a disturbance, with weights, with tails:
    LinearFlow.batch compiled against its numpy rows, array for array."""
    from bitrate_etc.flow import LinearFlow

    seen = collections.Counter()
    real = LinearFlow.batch

    def check(
        flow: Any, a: Any, j: int, count: int, delta: float, t_ref: float, tail: int = 0
    ) -> Any:
        B = real(flow, a, j, count, delta, t_ref, tail)
        if jit.data(flow) is not None:
            kept = flow.compiled
            flow.compiled = jit.UNUSED
            try:
                R = real(flow, a, j, count, delta, t_ref, tail)
            finally:
                flow.compiled = kept
            for f in (
                "t",
                "Z",
                "Phi",
                "V",
                "dV",
                "d2V",
                "d3V",
                "z2",
                "Phi_inf",
                "Vd",
                "de",
                "Vr",
                "w2",
            ):
                assert np.array_equal(getattr(B, f), getattr(R, f)), f
            assert (B.grow is None) == (R.grow is None)
            seen["tail" if tail else "equal"] += 1
            seen["weights"] += bool(flow.weights)
            seen["grow"] += B.grow is not None
        return B

    monkeypatch.setattr(LinearFlow, "batch", check)
    for name in ("paper/delayed-disturbed", "compare/real-3", "reliability/finite-late-3state"):
        be.simulate(be.load_experiment(ROOT / "examples" / f"{name}.toml"))
    assert min(seen["tail"], seen["equal"], seen["weights"], seen["grow"]) >= 3, seen


def test_the_compiled_greedy_is_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """ModalScheme.greedy compiled (coding._modal_kernels) against its Python reference on
    random block bounds (zeros, tiny and huge ones, inf), weights, budgets and targets,
    both modes: the same allocation and the same numerator, bit for bit."""
    from bitrate_etc.build import design_from_experiment
    from bitrate_etc.coding.modal import ModalScheme

    schemes = []
    for name in ("modal-3state", "modal-units-4state", "modal-cancel-5state"):
        d = design_from_experiment(
            be.load_experiment(ROOT / "examples" / "reliability" / f"{name}.toml")
        )
        assert isinstance(d.coding, ModalScheme)
        schemes.append(d.coding)
    rng = np.random.default_rng(7)
    cases = []
    for _ in range(3000):
        sch = schemes[int(rng.integers(len(schemes)))]
        d = 10.0 ** rng.uniform(-30, 30, sch.G)
        d[rng.random(sch.G) < 0.1] = 0.0
        if rng.random() < 0.02:
            d[int(rng.integers(sch.G))] = np.inf
        w = None if rng.random() < 0.5 else 10.0 ** rng.uniform(-3, 3, sch.G)
        budget = None if rng.random() < 0.2 else int(rng.integers(1, 2000))
        target = float(rng.choice([0.0, np.inf, 10.0 ** rng.uniform(-30, 30)]))
        fill = bool(rng.random() < 0.5)
        cases.append((sch, d, target, budget, w, fill))

    def run_all() -> list[Any]:
        out: list[Any] = []
        for sch, d, target, budget, w, fill in cases:
            try:
                alloc, reached = sch.greedy(d, target, budget, w, fill=fill)
            except (ValueError, ZeroDivisionError) as exc:
                out.append(type(exc).__name__)
                continue
            out.append((alloc, reached if reached == reached else "nan"))
        return out

    reference, compiled = _both(monkeypatch, run_all)
    assert compiled == reference
    assert sum(isinstance(r, tuple) and r[0] is not None for r in compiled) > 1000


def test_the_compiled_nu_terms_are_the_reference() -> None:
    """coding._modal_kernels.nu_terms against bounds.nu_term, value for value: small and
    large rates and times, either sign, ν = 0, the log domain and beyond binary64."""
    from bitrate_etc import bounds as bd
    from bitrate_etc.coding import _modal_kernels as K

    rng = np.random.default_rng(3)
    seen_log = seen_inf = 0
    for _ in range(4000):
        G = int(rng.integers(1, 6))
        nu = 10.0 ** rng.uniform(-12, 3, G)
        nu[rng.random(G) < 0.15] = 0.0
        mu = rng.choice([-1.0, 1.0], G) * 10.0 ** rng.uniform(-320, 3, G)
        tau = float(10.0 ** rng.uniform(-12, 3))
        if rng.random() < 0.3:  # rates whose μ τ lies around the log domain and beyond
            mu[0] = float(rng.uniform(600.0, 1000.0)) / tau
        got = K.nu_terms(nu, mu, tau, bd.NU_LOG_DOMAIN)
        want = np.array([bd.nu_term(float(n), float(m), tau) for n, m in zip(nu, mu, strict=True)])
        assert np.array_equal(got, want), (nu, mu, tau, got, want)
        seen_log += int(np.any(mu * tau > bd.NU_LOG_DOMAIN))
        seen_inf += int(np.any(np.isinf(want)))
    assert seen_log > 50 and seen_inf > 20


def test_the_compiled_nu_terms_rows_are_the_reference() -> None:
    """coding._modal_kernels.nu_terms_rows (the dense output's ν-terms, ModalScheme.dist_rows)
    against bounds.nu_term row by row: τ ≤ 0 rows of zeros, the log domain, +inf."""
    from bitrate_etc import bounds as bd
    from bitrate_etc.coding import _modal_kernels as K

    rng = np.random.default_rng(5)
    for _ in range(300):
        G, R = int(rng.integers(1, 6)), int(rng.integers(0, 40))
        nu = 10.0 ** rng.uniform(-12, 3, G)
        nu[rng.random(G) < 0.15] = 0.0
        mu = rng.choice([-1.0, 1.0], G) * 10.0 ** rng.uniform(-320, 3, G)
        taus = 10.0 ** rng.uniform(-12, 3, R)
        taus[rng.random(R) < 0.1] = 0.0
        got = K.nu_terms_rows(nu, mu, taus, bd.NU_LOG_DOMAIN)
        want = np.array(
            [
                [
                    bd.nu_term(float(n), float(m), float(t)) if t > 0 else 0.0
                    for n, m in zip(nu, mu, strict=True)
                ]
                for t in taus
            ]
        ).reshape(R, G)
        assert np.array_equal(got, want), (nu, mu, taus)


def test_modal_dense_rows_are_the_same_either_way(monkeypatch: pytest.MonkeyPatch) -> None:
    """ModalScheme.dist_rows compiled and its reference (dist at every row) give the same
    dense output on a disturbed modal run."""
    exp = be.load_experiment(scenario_path("delayed-disturbed")).with_updates(
        {"quantizer.kind": "modal", "simulation.horizon": 10.0, "channel.T_M": "auto"}
    )

    def run() -> Any:
        r = be.simulate(exp)
        return r.trajectory.N.tobytes(), r.trajectory.de.tobytes(), len(r.transmissions)

    reference, compiled = _both(monkeypatch, run)
    assert compiled == reference
