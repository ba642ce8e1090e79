"""Random-plant campaigns: seeded plants that a user would bring, run as a sweep.

A campaign asks the question a user asks first: *if* ``design`` *accepts my plant, will*
``simulate`` *keep the paper's guarantee on it?* It draws plants from a seeded generator
(:func:`random_experiment`), crosses each with the three triggers and both quantizers,
writes the runs as a zip sweep (every section of the experiment file is a swept key), runs
it with the sweep machinery (:func:`~bitrate_etc.sweep.runner.run_sweep`: process pool,
Dask, resumable) and tabulates the outcomes (:func:`outcome_table`):

* ``rejected`` by the design calculator, by the rule that failed;
* ``success``: the horizon reached, every monitor held;
* ``stopped``: a documented stop (``simulation.max_transmissions``);
* ``violation``: a guarantee failed (an abort, a monitor);
* ``error`` / ``internal_error``: a :class:`~bitrate_etc.errors.BitrateEtcError` at run
  time, or any other exception (a bug).

The generator draws, per plant: n in 1..6, m in 1..min(3, n); eigenvalues with at least one
unstable real mode or complex pair, the rest stable or unstable; A = S Λ S⁻¹ with a random
basis S of condition number 3 (100 for a fifth of the plants); B random, sometimes nearly
orthogonal to the left eigenvector of an unstable mode (nearly uncontrollable, large gains,
ill-conditioned P);
an LQR gain (random weights) or a pole placement; β fraction, p̄ in 6..24, ν > 0 with a
rotating, constant or zero signal for some; x0 uniform in [−3, 3]^n. For the delayed
trigger, T_M = "auto" (0.8 times the largest value the design accepts, or the paper's rule
when that is feasible: :func:`~bitrate_etc.build.choose_T_M`), with Δ_k = T_M.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..build import design_from_experiment
from ..errors import BitrateEtcError
from ..experiment import dump_experiment, parse_experiment, toml_value
from .spec import canonical_json

__all__ = [
    "FAMILIES",
    "QUANTIZERS",
    "TRIGGERS",
    "CampaignSpec",
    "Outcome",
    "outcome_table",
    "random_experiment",
    "wide_experiment",
    "write_campaign",
]

TRIGGERS = ("finite", "bounded", "delayed")
QUANTIZERS = ("hypercube", "modal")
#: the timing scheme's runs (``CampaignSpec(timing=True)``, ``campaign --timing``): its own
#: trigger, a channel of unknown delay uniform in [0, γ], γ a seeded fraction in
#: [0.05, 0.95] of the design's admissible delay bound (timing-scheme.md §8)
TIMING = ("threshold", "timing")
#: the plant generators (``CampaignSpec.families``, ``campaign --families``)
FAMILIES = ("classic", "wide")

#: the sections of an experiment file that a campaign run replaces (zip-swept keys)
_SECTIONS = (
    "plant",
    "controller",
    "performance",
    "channel",
    "disturbance",
    "initial",
    "simulation",
    "quantizer",
)


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign draws: ``plants`` plants from ``seed``, each with every trigger
    and quantizer listed, over ``horizon`` seconds."""

    seed: int = 2026
    plants: int = 100
    triggers: tuple[str, ...] = TRIGGERS
    quantizers: tuple[str, ...] = QUANTIZERS
    horizon: float = 30.0
    n_max: int = 6
    #: also run every plant with the timing scheme (:data:`TIMING`)
    timing: bool = False
    #: the plant generator: ``"classic"`` (:func:`random_experiment`, the meaning of the
    #: seeds of earlier campaigns) or ``"wide"`` (:func:`wide_experiment`)
    families: str = "classic"


def _eigenvalues(rng: np.random.Generator, n: int) -> list[complex]:
    """n eigenvalues, closed under conjugation, at least one with a positive real part."""
    out: list[complex] = []
    while len(out) < n:
        room = n - len(out)
        unstable = not any(z.real > 0 for z in out) or rng.random() < 0.35
        re = rng.uniform(0.05, 1.5) if unstable else -rng.uniform(0.05, 2.0)
        if room >= 2 and rng.random() < 0.4:
            im = rng.uniform(0.2, 3.0)
            out += [complex(re, im), complex(re, -im)]
        else:
            out.append(complex(re, 0.0))
    if not any(z.real > 0 for z in out):  # a last real stable mode made unstable
        out[-1] = complex(abs(out[-1].real) + 0.05, 0.0) if out[-1].imag == 0 else out[-1]
    return out


def _real_form(eigs: list[complex]) -> np.ndarray:
    """The real block-diagonal matrix with these eigenvalues (2x2 blocks for pairs)."""
    n = len(eigs)
    J = np.zeros((n, n))
    i = 0
    while i < n:
        z = eigs[i]
        if z.imag != 0.0:
            J[i : i + 2, i : i + 2] = [[z.real, z.imag], [-z.imag, z.real]]
            i += 2
        else:
            J[i, i] = z.real
            i += 1
    return J


def _in_random_basis(rng: np.random.Generator, J: np.ndarray) -> np.ndarray:
    """A = S J S⁻¹ in a random modal basis S = U Σ Vᵀ (U, V orthogonal) of condition number
    κ = 3, or 100 for a fifth of the plants (both generators draw it so)."""
    n = J.shape[0]
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    kappa = 100.0 if rng.random() < 0.2 else 3.0
    S = U @ np.diag(np.geomspace(1.0, kappa, n) if n > 1 else [1.0]) @ V.T
    A: np.ndarray = S @ J @ np.linalg.inv(S)
    return A


def random_experiment(rng: np.random.Generator, *, n_max: int = 6) -> dict[str, Any]:
    """One random experiment (a mapping in the experiment-file schema) without its trigger
    and quantizer, which the campaign sets.

    Every number comes from ``rng``; the mapping holds plain floats, so it round-trips
    through TOML exactly.
    """
    n = int(rng.integers(1, n_max + 1))
    m = int(rng.integers(1, min(3, n) + 1))
    eigs = _eigenvalues(rng, n)
    J = _real_form(eigs)
    A = _in_random_basis(rng, J)
    B = rng.normal(size=(n, m))
    if rng.random() < 0.15:  # nearly uncontrollable: B almost orthogonal to a left eigenvector
        w, vl = np.linalg.eig(A.T)
        j = int(np.argmax(w.real))
        v = np.real(vl[:, j]) if abs(w[j].imag) == 0 else np.real(vl[:, j] + vl[:, j].conj())
        v = v / np.linalg.norm(v)
        B = B - (1.0 - 0.05) * np.outer(v, v @ B)
    if rng.random() < 0.7:
        q, r = float(rng.choice([0.1, 1.0, 10.0])), float(rng.choice([0.1, 1.0, 10.0]))
        controller: dict[str, Any] = {
            "lqr": {"Q": (q * np.eye(n)).tolist(), "R": (r * np.eye(m)).tolist()}
        }
    else:
        poles = -np.sort(rng.uniform(0.5, 3.0, size=n))
        poles = poles - 0.05 * np.arange(n)  # distinct
        controller = {"poles": [float(p) for p in poles]}
    nu = 0.0
    disturbance: dict[str, Any] = {"nu": 0.0}
    if rng.random() < 0.3:
        nu = float(rng.choice([0.001, 0.01, 0.05]))
        signals = ["rotating", "constant", "zero"] if n >= 2 else ["constant", "zero"]
        signal = str(rng.choice(signals))
        disturbance = {"nu": nu, "signal": signal}
        if signal == "constant":
            disturbance["direction"] = rng.normal(size=n).tolist()
    data = {
        "plant": {"A": A.tolist(), "B": B.tolist()},
        "controller": controller,
        "performance": {
            "Q": np.eye(n).tolist(),
            "beta_fraction": float(rng.choice([0.3, 0.6, 0.8])),
            "a": 1.2,
            "V0": "auto",
            "Vd0_factor": 1.1,
        },
        "channel": {"pbar": int(rng.integers(6, 25)), "T_fraction": 0.5},
        "disturbance": disturbance,
        "initial": {
            "x0": rng.uniform(-3.0, 3.0, size=n).tolist(),
            "xhat0": [0.0] * n,
            "de0_factor": 2.0,
        },
    }
    if nu > 0.0:  # V_d(t0) = max(1.1 V(x0), 2 V0): (7) needs V_d(t0) > V0
        _vd0_above_v0(data)
    return data


#: the ``"wide"`` generator's mode families, with their weights (:func:`wide_experiment`)
WIDE_MODES = {
    "real": 0.2,
    "pair": 0.12,
    "fast": 0.14,
    "jordan": 0.12,
    "jordan_pair": 0.08,
    "marginal": 0.1,
    "double_integrator": 0.1,
    "oscillator": 0.14,
}
#: the disturbance signals the ``"wide"`` generator draws (``rotating`` needs n >= 2)
WIDE_SIGNALS = ("zero", "rotating", "constant", "exosystem", "random")


def _wide_block(rng: np.random.Generator, kind: str, room: int) -> np.ndarray:
    """One block of the real Jordan form: its size fits in ``room``."""

    def real_rate() -> float:
        return float(rng.uniform(0.05, 1.5) if rng.random() < 0.6 else -rng.uniform(0.05, 2.0))

    def pair(re: float, im: float) -> np.ndarray:
        return np.array([[re, im], [-im, re]])

    if kind == "fast":
        return np.array([[float(rng.uniform(5.0, 20.0))]])
    if kind == "pair" and room >= 2:
        return pair(real_rate(), float(rng.uniform(0.2, 3.0)))
    if kind == "oscillator" and room >= 2:  # unstable, with a large imaginary part
        return pair(float(rng.uniform(0.05, 1.5)), float(rng.uniform(3.0, 20.0)))
    if kind == "jordan" and room >= 2:  # a defective real block of size 2 or 3
        size = int(rng.integers(2, min(3, room) + 1))
        return real_rate() * np.eye(size) + np.eye(size, k=1)
    if kind == "jordan_pair" and room >= 4:  # a defective complex block [[C, I], [0, C]]
        C = pair(real_rate(), float(rng.uniform(0.2, 5.0)))
        return np.block([[C, np.eye(2)], [np.zeros((2, 2)), C]])
    if kind == "double_integrator" and room >= 2:
        return np.array([[0.0, 1.0], [0.0, 0.0]])
    if kind == "marginal":  # on or near the imaginary axis
        re = float(rng.choice([0.0, 1e-3, -1e-3]))
        if room >= 2 and rng.random() < 0.5:
            return pair(re, float(rng.uniform(0.5, 3.0)))
        return np.array([[re]])
    return np.array([[real_rate()]])


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random symmetric positive definite matrix (condition up to ~1e3)."""
    M = rng.normal(size=(n, n))
    S = M @ M.T / n + 1e-3 * np.eye(n)
    S = 0.5 * (S + S.T) * float(10.0 ** rng.uniform(-1.0, 1.0))
    return S


def wide_experiment(rng: np.random.Generator, *, n_max: int = 8) -> dict[str, Any]:
    """One random experiment of the ``"wide"`` families: what users bring beyond
    :func:`random_experiment`'s plants.

    Per plant: n in 1..n_max, m in 1..n; the real Jordan form drawn from
    :data:`WIDE_MODES` (slow real modes and pairs, fast real modes +5..+20, defective real
    and complex blocks, modes on or near the imaginary axis, double integrators, unstable
    pairs with imaginary parts 3..20), at least one mode with Re ≥ 0; A = S J S⁻¹ (κ(S) 3
    or 100), then for a quarter of the plants a diagonal change of units spanning
    1e-3..1e3 (A = D A D⁻¹, B = D B); an LQR gain with random SPD weights, scalar weights,
    or a pole placement (complex poles too); performance Q = I or random SPD; a in
    {1.05, 1.2, 2}, β fraction 0.3, 0.6 or 0.8 (a·β fraction ≥ 1, W ≤ 0 of (15a), for a
    few), p̄ in 4..52, T fraction 0.5 or in [0.1, 0.9]; ν > 0 for 30 % with every signal
    of :data:`WIDE_SIGNALS`; for a quarter of the undisturbed plants sampled sensing
    (period 1 ms, 10 ms or 0.1 s, lookahead 0 or half a period); the bit policy
    ``"minimum"``, ``"max"`` or a list; the delayed trigger's T_M ``"auto"``,
    ``"paper"`` or a number, with Δ_k = T_M or 0. The run settings (``simulation``,
    ``channel.T_M``) ride in the mapping's ``"campaign"`` key, which :func:`campaign_runs`
    reads and removes.
    """
    n = int(rng.integers(1, n_max + 1))
    m = int(rng.integers(1, n + 1))
    kinds, weights = list(WIDE_MODES), np.array(list(WIDE_MODES.values()))
    blocks: list[np.ndarray] = []
    room = n
    while room > 0:
        blk = _wide_block(rng, str(rng.choice(kinds, p=weights / weights.sum())), room)
        blocks.append(blk)
        room -= blk.shape[0]
    J = np.zeros((n, n))
    i = 0
    for blk in blocks:
        k = blk.shape[0]
        J[i : i + k, i : i + k] = blk
        i += k
    if not np.any(np.linalg.eigvals(J).real >= 0.0):  # something to stabilize
        J[0, 0] = abs(J[0, 0]) + 0.05
    A = _in_random_basis(rng, J)
    B = rng.normal(size=(n, m))
    if rng.random() < 0.25:  # bad units: entries of A and B spanning 1e-3..1e3
        d = 10.0 ** rng.uniform(-1.5, 1.5, size=n)
        A = (d[:, None] * A) / d[None, :]
        B = d[:, None] * B
    u = rng.random()
    controller: dict[str, Any]
    if u < 0.45:
        controller = {"lqr": {"Q": _spd(rng, n).tolist(), "R": _spd(rng, m).tolist()}}
    elif u < 0.7:
        q, r = float(rng.choice([0.1, 1.0, 10.0])), float(rng.choice([0.1, 1.0, 10.0]))
        controller = {"lqr": {"Q": (q * np.eye(n)).tolist(), "R": (r * np.eye(m)).tolist()}}
    else:
        poles: list[Any] = []
        while len(poles) < n:
            re = -float(rng.uniform(0.5, 3.0)) - 0.05 * len(poles)
            if n - len(poles) >= 2 and rng.random() < 0.3:
                im = float(rng.uniform(0.2, 2.0))
                poles += [[re, im], [re, -im]]
            else:
                poles.append(re)
        controller = {"poles": poles}
    a = float(rng.choice([1.05, 1.2, 2.0]))
    fractions = [0.3, 0.6, 0.8] if rng.random() < 0.1 else [f for f in (0.3, 0.6, 0.8) if a * f < 1]
    pbar = int(rng.integers(4, 53))
    t_fraction = 0.5 if rng.random() < 0.5 else float(rng.uniform(0.1, 0.9))
    nu = 0.0
    disturbance: dict[str, Any] = {"nu": 0.0}
    if rng.random() < 0.3:
        nu = float(rng.choice([0.001, 0.01, 0.05]))
        signals = [s for s in WIDE_SIGNALS if n >= 2 or s != "rotating"]
        signal = str(rng.choice(signals))
        disturbance = {"nu": nu, "signal": signal}
        if signal == "constant":
            disturbance["direction"] = rng.normal(size=n).tolist()
        elif signal == "exosystem":  # v = E w, w rotating at omega: ||E w(t)|| <= ||E||_2 = nu
            omega = float(rng.uniform(0.1, 5.0))
            E = rng.normal(size=(n, 2))
            E = E * (0.99 * nu / float(np.linalg.norm(E, 2)))
            disturbance.update(S=[[0.0, omega], [-omega, 0.0]], E=E.tolist(), w0=[1.0, 0.0])
        elif signal == "random":
            disturbance.update(hold=float(rng.uniform(0.1, 1.0)), seed=int(rng.integers(2**31)))
    run: dict[str, Any] = {"bits": str(rng.choice(["minimum", "max", "list"]))}
    if run["bits"] == "list":  # the paper's Sim2: pbar for the first transmissions
        run["bits"] = [pbar] * int(rng.integers(1, 5))
    if nu == 0.0 and rng.random() < 0.25:
        h = float(rng.choice([1e-3, 1e-2, 0.1]))
        run["sensor_period"] = h
        run["sensor_lookahead"] = float(rng.choice([0.0, 0.5 * h]))
    u = rng.random()
    run["T_M"] = (
        "auto" if u < 0.6 else "paper" if u < 0.8 else float(rng.choice([1e-6, 1e-5, 1e-4]))
    )
    run["delay"] = "T_M" if rng.random() < 0.7 else 0.0
    data = {
        "plant": {"A": A.tolist(), "B": B.tolist()},
        "controller": controller,
        "performance": {
            "Q": (np.eye(n) if rng.random() < 0.5 else _spd(rng, n)).tolist(),
            "beta_fraction": float(rng.choice(fractions)),
            "a": a,
            "V0": "auto",
            "Vd0_factor": 1.1,
        },
        "channel": {"pbar": pbar, "T_fraction": t_fraction},
        "disturbance": disturbance,
        "initial": {
            "x0": rng.uniform(-3.0, 3.0, size=n).tolist(),
            "xhat0": [0.0] * n,
            "de0_factor": 2.0,
        },
    }
    if nu > 0.0:
        _vd0_above_v0(data)
    data["campaign"] = run
    return data


def _vd0_above_v0(data: dict[str, Any]) -> None:
    try:
        probe = design_from_experiment(
            parse_experiment({"title": "probe", **data}, source="<campaign>"), strict=False
        )
    except BitrateEtcError:
        return  # rejected whatever V_d(t0) is; the campaign counts it
    V_x0 = probe.V(probe.x0)
    if V_x0 * 1.1 / 2.0 <= probe.V0 and math.isfinite(probe.V0):
        perf = dict(data["performance"])
        perf.pop("Vd0_factor")
        perf["Vd0"] = 2.0 * probe.V0
        data["performance"] = perf


def _with_trigger(
    data: dict[str, Any],
    trigger: str,
    quantizer: str,
    horizon: float,
    run: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The campaign run of one plant, trigger and quantizer (``run``: the ``"wide"``
    plant's run settings, :func:`wide_experiment`)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    out["simulation"] = {"horizon": horizon, "trigger": trigger, "bits": "minimum"}
    out["quantizer"] = {"kind": quantizer}
    if run is None:
        if trigger == "delayed":  # T_M by the design's feasible rule, Delta_k = T_M
            out["channel"] = {**out["channel"], "T_M": "auto", "delay": "T_M"}
        return out
    bits = run["bits"]
    # the finite trigger bounds no p_k ("max" and a list of pbar need one), the modal
    # scheme allocates its own bits (no list): those runs take the minimum
    if trigger == "finite" or (quantizer == "modal" and isinstance(bits, list)):
        bits = "minimum"
    out["simulation"]["bits"] = bits
    if "sensor_period" in run and trigger != "threshold":
        out["simulation"]["sensor_period"] = run["sensor_period"]
        out["simulation"]["sensor_lookahead"] = run["sensor_lookahead"]
    if trigger == "delayed":
        out["channel"] = {**out["channel"], "T_M": run["T_M"], "delay": run["delay"]}
    return out


def campaign_runs(spec: CampaignSpec) -> list[dict[str, Any]]:
    """Every run of the campaign, in a fixed order: plant by plant, then trigger, then
    quantizer (then the timing scheme's run, with ``spec.timing``)."""
    if spec.families not in FAMILIES:
        raise ValueError(f"unknown plant families {spec.families!r}; use one of {FAMILIES}")
    rng = np.random.default_rng(spec.seed)
    runs: list[dict[str, Any]] = []
    for i in range(spec.plants):
        run: dict[str, Any] | None = None
        if spec.families == "wide":
            data = wide_experiment(rng, n_max=spec.n_max)
            run = data.pop("campaign")
        else:
            data = random_experiment(rng, n_max=spec.n_max)
        for trigger in spec.triggers:
            for quantizer in spec.quantizers:
                runs.append(_with_trigger(data, trigger, quantizer, spec.horizon, run))
        if spec.timing:  # its own generator: the plants are those of the campaign without it
            runs.append(_with_timing(data, np.random.default_rng([spec.seed, 14, i]), spec))
    return runs


def _with_timing(
    data: dict[str, Any], rng: np.random.Generator, spec: CampaignSpec
) -> dict[str, Any]:
    """The timing scheme's run of one plant: Δ_k uniform in [0, γ], γ a fraction in
    [0.05, 0.95] of the admissible delay bound of the plant's design
    (:func:`~bitrate_etc.coding._timing_math.admissible_gamma`; 1 ms where the design is
    rejected anyway), seeded delays."""
    from ..coding._timing_math import admissible_gamma

    out = _with_trigger(data, TIMING[0], TIMING[1], spec.horizon)
    frac = float(rng.uniform(0.05, 0.95))
    out["simulation"]["seed"] = int(rng.integers(2**31))
    gamma = 1e-3
    try:
        base = {**out, "simulation": {**out["simulation"], "trigger": "finite"}}
        base["quantizer"] = {"kind": "hypercube"}
        paper = design_from_experiment(parse_experiment({"title": "probe", **base}), strict=False)
        adm = admissible_gamma(paper, gamma_max=10.0, rtol=1e-3)["admissible"]
        if adm > 0.0 and math.isfinite(adm):
            gamma = float(frac * adm)
    except (BitrateEtcError, ValueError, ArithmeticError):
        pass
    # the wide families draw both delay models: Delta_k uniform in [0, gamma], or gamma
    pattern = "uniform" if spec.families == "classic" or rng.random() < 0.5 else "worst"
    out["channel"] = {**out["channel"], "delay": pattern, "delay_bound": gamma}
    return out


def write_campaign(spec: CampaignSpec, folder: str | Path) -> Path:
    """Write the campaign as a sweep: ``base.toml`` and ``campaign.toml`` (a zip grid over
    the experiment's sections) in ``folder``; returns the sweep file's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    runs = campaign_runs(spec)
    if not runs:
        raise ValueError("a campaign needs at least one run")
    base = parse_experiment({"title": "campaign base", **runs[0]}, source="<campaign>")
    (folder / "base.toml").write_text(dump_experiment(base), encoding="utf-8")
    lines = [
        f'title = "random-plant campaign: seed {spec.seed}, {spec.plants} plants"',
        'base = "base.toml"',
        'mode = "zip"',
        "",
        "[grid]",
    ]
    for section in _SECTIONS:
        values = [canonical_json(r.get(section, {})) for r in runs]
        # TOML inline tables from canonical JSON: the JSON of a table of numbers, strings
        # and lists is valid TOML once keys are bare and `:` is `=`
        lines.append(f'"{section}" = [')
        lines += [f"  {_json_to_toml(v)}," for v in values]
        lines.append("]")
    lines += ["", "[run]", "output_grid = 200", "keep_transmissions = false", ""]
    path = folder / "campaign.toml"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _json_to_toml(text: str) -> str:
    return toml_value(json.loads(text))


@dataclass(frozen=True)
class Outcome:
    """One row of the outcome table."""

    trigger: str
    quantizer: str
    runs: int
    rejected: dict[str, int]
    success: int
    stopped: int
    violation: int
    error: int
    internal_error: int

    @property
    def accepted(self) -> int:
        return self.runs - sum(self.rejected.values())


def outcome_table(runs: Any) -> list[Outcome]:
    """Outcomes by trigger and quantizer from a sweep's runs table (a DataFrame with the
    swept ``simulation``/``quantizer`` columns, ``status`` and ``reason``)."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for sim, quant, status, reason in zip(
        runs["simulation"], runs["quantizer"], runs["status"], runs["reason"], strict=True
    ):
        key = (json.loads(sim)["trigger"], json.loads(quant)["kind"])
        r = rows.setdefault(
            key,
            {
                "runs": 0,
                "rejected": {},
                "success": 0,
                "stopped": 0,
                "violation": 0,
                "error": 0,
                "internal_error": 0,
            },
        )
        r["runs"] += 1
        if status in ("infeasible", "invalid"):
            why = reason or status
            r["rejected"][why] = r["rejected"].get(why, 0) + 1
        elif status in r:
            r[status] += 1
        else:
            r["error"] += 1
    order = {t: i for i, t in enumerate(TRIGGERS)}
    return [
        Outcome(trigger=t, quantizer=q, **v)
        for (t, q), v in sorted(rows.items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][1]))
    ]


def outcome_markdown(table: list[Outcome]) -> str:
    """The outcome table in Markdown, then the rejections by reason."""
    head = (
        "| trigger | quantizer | runs | rejected | accepted | success | stopped | "
        "violation | error | internal error |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"
    )
    body = ""
    for o in table:
        body += (
            f"| {o.trigger} | {o.quantizer} | {o.runs} | {sum(o.rejected.values())} | "
            f"{o.accepted} | {o.success} | {o.stopped} | {o.violation} | {o.error} | "
            f"{o.internal_error} |\n"
        )
    tot = [sum(getattr(o, f) for o in table) for f in ("runs", "accepted", "success")]
    bad = sum(o.violation + o.error + o.internal_error for o in table)
    body += (
        f"| **all** | | {tot[0]} | {tot[0] - tot[1]} | {tot[1]} | {tot[2]} | | "
        f"{bad} (failed) | | |\n"
    )
    reasons: dict[str, int] = {}
    for o in table:
        for k, v in o.rejected.items():
            reasons[k] = reasons.get(k, 0) + v
    rej = "\n| rejected because (parameter: rule) | runs |\n|---|---:|\n" + "".join(
        f"| {k} | {v} |\n" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])
    )
    return head + body + rej
