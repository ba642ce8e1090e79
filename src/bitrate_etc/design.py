"""The design calculator: every constant of the paper, every assumption checked.

:func:`build_design` (or :meth:`Design.from_experiment`) returns a frozen
:class:`Design` or raises :class:`~bitrate_etc.errors.InfeasibleDesign` naming the
parameter, the rule (equation or assumption of the paper) and the numbers.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from . import bounds as bd
from . import rates
from ._linalg import FloatArray, as_matrix, inf_norm, is_hurwitz, two_norm
from .channel import Channel, ConstantDelay, Instantaneous, RateLimited
from .coding.quantizer import GUARD
from .errors import InfeasibleDesign, InvalidExperiment
from .plant import Plant, design_gain

if TYPE_CHECKING:
    from .experiment import Experiment

__all__ = ["Check", "Design", "TMRule", "TriggerKind", "build_design", "choose_T_M"]

TriggerKind = Literal["finite", "bounded", "delayed"]
_SIM_TM_FACTOR = 0.8  # Section VI: T_M = 0.8 min{Γ1(1,1), T, T*}
#: ``channel.T_M`` rules: ``"paper"`` is Section VI's 0.8 min{Γ1(1,1), T, T*};
#: ``"auto"`` is that value when it meets every condition on T_M, else 0.8 times the
#: largest T_M that meets them (see :func:`choose_T_M`)
TMRule = Literal["auto", "paper"]
#: The largest condition number of P the design accepts: beyond it the loop's quadratic
#: forms and ‖PBK‖ lose the precision the simulation needs (measured on random-plant
#: campaigns: the plant's x̂ = x − x_e and the decoder's drift apart by 1e-6 to 3e-4 at
#: κ(P) = 4e8 to 4e9, and encoder and decoder disagree at 1e14; docs/reliability.md).
KAPPA_P_MAX = 1e8


@dataclass(frozen=True)
class Check:
    """One assumption of the paper, its value and its verdict."""

    name: str
    rule: str
    value: float
    limit: float
    relation: str
    ok: bool
    detail: str = ""
    #: False for checks that inform but do not make the design infeasible
    binding: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {
            "binding": self.binding,
            "name": self.name,
            "rule": self.rule,
            "value": _json_float(self.value),
            "limit": _json_float(self.limit),
            "relation": self.relation,
            "ok": bool(self.ok),
            "detail": self.detail,
        }


def _json_float(x: float) -> float | str:
    if math.isfinite(x):
        return float(x)
    return "inf" if x > 0 else ("-inf" if x < 0 else "nan")


@dataclass(frozen=True, eq=False)
class Design:
    """A checked design: the constants of Sections III to V for one plant and scenario.

    Attributes follow the paper's symbols (see the docstrings of :mod:`bitrate_etc.bounds`).
    ``x0``, ``xhat0``, ``de0`` and ``Vd0`` are the initial data of the zoom-in stage.
    """

    title: str
    plant: Plant
    K: FloatArray
    Q: FloatArray
    P: FloatArray
    Abar: FloatArray
    trigger: TriggerKind
    beta: float
    a: float
    sigma: float
    W: float
    w: float
    theta: float
    c: float
    c1: float
    c2: float
    V0: float
    nu: float
    T: float
    T_M: float
    pbar: int
    gamma1: float
    channel: Channel
    x0: FloatArray
    xhat0: FloatArray
    de0: float
    Vd0: float
    t0: float
    checks: tuple[Check, ...]
    constants: bd.LemmaConstants = field(repr=False)
    #: the coding scheme: ``None`` for the paper's hypercube quantizer (13), else a
    #: :class:`~bitrate_etc.coding.modal.ModalScheme` (see :func:`bitrate_etc.modal.modal_design`)
    coding: Any = field(default=None, repr=False)
    #: T* of Section V for ``constants``, or ``None`` until first asked for (only the
    #: delayed trigger's Assumption (A) needs it to build the design); see :attr:`T_star`
    t_star_value: float | None = field(default=None, repr=False)
    #: how T_M was chosen: ``"given"`` (a number in the file), ``"paper"`` or ``"auto: ..."``
    #: with the reason (see :func:`choose_T_M`); ``"none"`` for instantaneous triggers
    T_M_rule: str = "none"

    @property
    def T_star(self) -> float:
        """T* = min{τ ≥ 0 : φ(τ, 1/2^p̄) = 1} (Section V, before Assumption (A)), from
        :attr:`constants`; computed on first use and kept."""
        if self.t_star_value is None:
            object.__setattr__(self, "t_star_value", bd.T_star(self.constants))
        return self.t_star_value  # type: ignore[return-value]

    # ------------------------------------------------------------------ basic quantities
    @property
    def A(self) -> FloatArray:
        return self.plant.A

    @property
    def B(self) -> FloatArray:
        return self.plant.B

    @property
    def n(self) -> int:
        return self.plant.n

    @property
    def normA(self) -> float:
        """‖A‖₂ of the plant (the modal scheme's constants use its modal rate μ̄ in its
        place: :attr:`mu_bar`)."""
        return two_norm(self.A)

    @property
    def mu_bar(self) -> float | None:
        """The modal rate μ̄ that the modal scheme's Lemma IV.1 constants use in place of
        ‖A‖₂ (docs/theory/modal-quantizer.md); ``None`` for the paper's hypercube."""
        return None if self.coding is None else self.constants.normA

    @property
    def normA_inf(self) -> float:
        """‖A‖∞."""
        return inf_norm(self.A)

    @property
    def c3(self) -> float:
        """(w+θ) / (W (e^{(w+θ)T} − 1)): ρ_T(b) = c3 (1 − b) + 1 (18)."""
        return self.constants.c3

    def V(self, x: FloatArray) -> float:
        """V(x) = xᵀ P x, with P from (6)."""
        return float(x @ self.P @ x)

    def Vd(self, t: float) -> float:
        """V_d(t) = (V_d(t0) − V0) e^{−β(t − t0)} + V0, eq. (7)."""
        return (self.Vd0 - self.V0) * math.exp(-self.beta * (t - self.t0)) + self.V0

    def eps(self, de: float, t: float) -> float:
        """ε(t) = d_e(t) / (c √V_d(t)), eq. (16)."""
        return de / (self.c * math.sqrt(self.Vd(t)))

    @property
    def b0(self) -> float:
        """b(t0) = V(x(t0)) / V_d(t0), eq. (14)."""
        return self.V(self.x0) / self.Vd0

    @property
    def eps0(self) -> float:
        """ε(t0) (for the modal scheme: its numerator N(t0) in place of d_e(t0))."""
        if self.coding is not None:
            return self.eps(self.coding.numerator(self.coding.initial(self.de0)), self.t0)
        return self.eps(self.de0, self.t0)

    @property
    def quantizer(self) -> str:
        """``"hypercube"`` (the paper's) or ``"modal"``."""
        return "hypercube" if self.coding is None else str(self.coding.name)

    def delay(self, p: int) -> float:
        """Δ(t, p) of the channel."""
        return self.channel.delay(p)

    # ------------------------------------------------------------------ data rates
    @property
    def necessary_rate_bps(self) -> float:
        """(tr A + nβ/2) log2 e (Proposition III.2)."""
        return rates.necessary_rate_bps(self.A, self.beta)

    @property
    def sufficient_rate_bps(self) -> float:
        """n (‖A‖∞ + β/2) log2 e (Corollary IV.4)."""
        return rates.sufficient_rate_bps(self.A, self.beta)

    def necessary_bits(self, t: float | FloatArray) -> float | FloatArray:
        """B(t, t0) of (10) with E(t0) the hypercube of half-width d_e(t0)."""
        return rates.necessary_bits(t, self.t0, self.A, self.beta, self.P, self.de0, self.Vd0)

    def sufficient_bits(self, t: float | FloatArray) -> float | FloatArray:
        """The Corollary IV.4 bound on the bits sent up to t_k (as a function of t_k)."""
        return rates.sufficient_bits_cor44(t, self.t0, self.A, self.beta, self.eps0)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """The keys of ``bitrate-etc design --json``."""
        return {
            "title": self.title,
            "n": self.n,
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "K": self.K.tolist(),
            "Q": self.Q.tolist(),
            "P": self.P.tolist(),
            "Abar_eigenvalues": [
                [float(z.real), float(z.imag)] for z in np.linalg.eigvals(self.Abar)
            ],
            "trigger": self.trigger,
            "beta": self.beta,
            "a": self.a,
            "sigma": self.sigma,
            "W": self.W,
            "w": self.w,
            "theta": self.theta,
            "c": self.c,
            "c1": self.c1,
            "c2": self.c2,
            "c3": self.c3,
            "V0": self.V0,
            "nu": self.nu,
            "gamma1": _json_float(self.gamma1),
            "T": self.T,
            "T_star": _json_float(self.T_star),
            "T_M": self.T_M,
            "T_M_rule": self.T_M_rule,
            "pbar": self.pbar,
            "channel": self.channel.to_dict(),
            "x0": self.x0.tolist(),
            "xhat0": self.xhat0.tolist(),
            "de0": self.de0,
            "Vd0": self.Vd0,
            "t0": self.t0,
            "b0": self.b0,
            "eps0": self.eps0,
            "h_ch0": _json_float(bd.h_ch(self.constants, self.eps0, self.b0)),
            "quantizer": self.quantizer,
            "norm_A_2": self.normA,
            "norm_A_inf": self.normA_inf,
            "modal_rate_mu_bar": self.mu_bar,
            "necessary_rate_bps": self.necessary_rate_bps,
            "sufficient_rate_bps": self.sufficient_rate_bps,
            "assumptions": [c.to_dict() for c in self.checks],
        }

    @classmethod
    def from_experiment(cls, exp: Experiment, *, strict: bool = True) -> Design:
        """Build the design an experiment file describes (``[quantizer] kind`` included)."""
        if getattr(exp.quantizer, "kind", "hypercube") == "modal":
            from .modal import modal_design

            if exp.simulation.trigger == "delayed" and exp.channel.T_M == "auto":
                return _modal_auto_T_M(exp, strict)
            return modal_design(design_from_experiment(exp, strict=strict), strict=strict)
        return design_from_experiment(exp, strict=strict)


# ============================================================================ building


def _fail(check: Check, parameter: str) -> InfeasibleDesign:
    return InfeasibleDesign(check.detail, parameter=parameter, rule=check.rule)


def build_design(
    plant: Plant | Any,
    K: Any,
    Q: Any,
    *,
    x0: Any,
    beta: float | None = None,
    beta_fraction: float | None = None,
    a: float = 1.2,
    sigma: float = 0.9,
    V0: float | Literal["auto"] = "auto",
    nu: float = 0.0,
    Vd0: float | None = None,
    Vd0_factor: float | None = None,
    xhat0: Any = None,
    de0: float | None = None,
    de0_factor: float | None = None,
    t0: float = 0.0,
    pbar: int = 12,
    T: float | None = None,
    T_fraction: float | None = None,
    T_M: float | TMRule = "auto",
    channel: Channel | None = None,
    trigger: TriggerKind = "bounded",
    title: str = "",
    strict: bool = True,
) -> Design:
    """Compute every constant of the paper for one scenario and check every assumption.

    Parameters mirror the experiment file (``docs/experiment-file.md``). ``channel``
    defaults to :class:`~bitrate_etc.channel.Instantaneous`; for ``trigger="delayed"``
    pass e.g. ``ConstantDelay(1.1e-3)``. With ``strict`` (the default) the first failed
    assumption raises :class:`~bitrate_etc.errors.InfeasibleDesign`; otherwise the
    failures are only recorded in ``Design.checks``.
    """
    plant = Plant.coerce(plant)
    n = plant.n
    K = as_matrix(K, "controller.K", (plant.m, n))
    Q = as_matrix(Q, "performance.Q", (n, n))
    checks: list[Check] = []

    def record(check: Check, parameter: str) -> None:
        checks.append(check)
        if strict and check.binding and not check.ok:
            raise _fail(check, parameter)

    # --- structure: stabilizability, Hurwitz, Q > 0 ---------------------------------
    bad = plant.uncontrollable_unstable_modes()
    record(
        Check(
            "stabilizable",
            "Section II",
            float(len(bad)),
            0.0,
            "==",
            not bad,
            "(A, B) is not stabilizable: eigenvalue(s) "
            + ", ".join(f"{z.real:.6g}{z.imag:+.6g}j" for z in bad)
            + " with Re >= 0 fail the PBH rank test (Section II assumes (A, B) stabilizable)"
            if bad
            else "(A, B) stabilizable",
        ),
        "plant",
    )
    Abar = plant.A + plant.B @ K
    abar_eigs = np.linalg.eigvals(Abar)
    hurwitz = is_hurwitz(Abar)
    record(
        Check(
            "Abar_hurwitz",
            "Section II",
            float(np.max(abar_eigs.real)),
            0.0,
            "<",
            hurwitz,
            f"K does not stabilize: A + BK has eigenvalues "
            f"{', '.join(f'{z.real:.6g}{z.imag:+.6g}j' for z in abar_eigs)} "
            "(Section II requires A + BK Hurwitz)"
            if not hurwitz
            else "A + BK Hurwitz",
        ),
        "controller.K",
    )
    if not hurwitz:  # nothing below exists without P
        raise _fail(checks[-1], "controller.K")
    q_sym = bool(np.allclose(Q, Q.T, rtol=0, atol=1e-12 * max(1.0, float(np.abs(Q).max()))))
    q_eigs = np.linalg.eigvalsh(0.5 * (Q + Q.T))
    q_ok = q_sym and q_eigs[0] > 0
    record(
        Check(
            "Q_positive_definite",
            "(6)",
            float(q_eigs[0]),
            0.0,
            ">",
            q_ok,
            (
                "`performance.Q` is not symmetric"
                if not q_sym
                else f"`performance.Q` is not positive definite: lambda_min(Q) = {q_eigs[0]:.6g} "
                "(the Lyapunov equation (6) needs Q symmetric positive definite)"
            )
            if not q_ok
            else "Q symmetric positive definite",
        ),
        "performance.Q",
    )
    if not q_ok:
        raise _fail(checks[-1], "performance.Q")
    Q = 0.5 * (Q + Q.T)
    P = solve_continuous_lyapunov(Abar.T, -Q)
    P = 0.5 * (P + P.T)
    lamP = np.linalg.eigvalsh(P)
    lmP, lMP, lmQ = float(lamP[0]), float(lamP[-1]), float(q_eigs[0])
    kappa_P = lMP / lmP if lmP > 0 else math.inf
    record(
        Check(
            "P_conditioning",
            "binary64 precision (docs/numerics.md)",
            kappa_P,
            KAPPA_P_MAX,
            "<=",
            kappa_P <= KAPPA_P_MAX,
            f"P of (6) has condition number lambda_M(P)/lambda_m(P) = {kappa_P:.3g} > "
            f"{KAPPA_P_MAX:.0e}: V = x'Px, its derivatives and c of Lemma IV.1 (here "
            "||PBK|| is huge) cannot be evaluated in binary64 to the precision the event "
            "detector certifies; a nearly uncontrollable (A, B) or a large gain K does this "
            "(try `controller.lqr` with a larger R, or fewer/closer poles)",
        ),
        "controller",
    )

    # --- beta, W, w, theta, c -------------------------------------------------------
    if (beta is None) == (beta_fraction is None):
        raise InvalidExperiment(
            "give exactly one of `beta` or `beta_fraction`", parameter="performance.beta"
        )
    if beta is None:
        beta = float(beta_fraction) * lmQ / lMP  # type: ignore[arg-type]
    if not (beta > 0 and math.isfinite(beta)):
        raise InvalidExperiment(
            f"`performance.beta` must be positive; got {beta!r}", parameter="performance.beta"
        )
    if not a > 1:
        raise InvalidExperiment(
            f"`performance.a` must exceed 1 (15a); got {a!r}", parameter="performance.a"
        )
    if not 0 < sigma < 1:
        raise InvalidExperiment(
            f"`performance.sigma` must lie in (0, 1) (15b); got {sigma!r}",
            parameter="performance.sigma",
        )
    ratio = lmQ / lMP
    W = ratio - a * beta
    record(
        Check(
            "W_positive",
            "(15a)",
            W,
            0.0,
            ">",
            W > 0,
            f"W = lambda_min(Q)/lambda_max(P) - a*beta = {ratio:.6g} - {a:.6g}*{beta:.6g} = "
            f"{W:.6g} is not positive ((15a) requires W > 0: lower beta below "
            f"{ratio / a:.6g} or a)",
        ),
        "performance.beta",
    )
    w = ratio - beta
    min_re = float(np.min(np.linalg.eigvals(plant.A).real))
    record(
        Check(
            "prop_III2_hypothesis",
            "Proposition III.2",
            min_re + beta,
            0.0,
            ">=",
            min_re + beta >= 0,
            f"min Re eig(A + beta I) = {min_re + beta:.6g} < 0: Proposition III.2's necessary "
            "rate (tr A + n beta/2) log2 e assumes min Re eig(A + beta I) >= 0; the modes "
            "faster than -beta need no bits and the reported necessary rate is then only a "
            "lower bound of a lower bound (informational, not a design requirement)",
            binding=False,
        ),
        "plant.A",
    )
    normA = two_norm(plant.A)
    theta = normA + beta / 2.0
    normPBK = two_norm(P @ plant.B @ K)
    if normPBK == 0:
        raise InfeasibleDesign(
            "‖PBK‖ = 0: K = 0 leaves nothing to transmit",
            parameter="controller.K",
            rule="Lemma IV.1",
        )
    c = W * math.sqrt(lmP) / (2.0 * math.sqrt(n) * normPBK)

    # --- nu, V0 (15b), c1, c2 ---------------------------------------------------------
    if not nu >= 0:
        raise InvalidExperiment(
            f"`disturbance.nu` must be >= 0; got {nu!r}", parameter="disturbance.nu"
        )
    normP = two_norm(P)
    sqrtV0_min = 2.0 * normP * nu / (sigma * (a - 1.0) * beta * math.sqrt(lmP))
    V0_val = sqrtV0_min**2 if V0 == "auto" else float(V0)
    ok15b = math.sqrt(V0_val) >= sqrtV0_min * (1.0 - 1e-12) and (nu == 0 or V0_val > 0)
    record(
        Check(
            "V0_condition",
            "(15b)",
            math.sqrt(V0_val),
            sqrtV0_min,
            ">=",
            ok15b,
            f"V0 = {V0_val:.6g} is too small for nu = {nu:.6g}: (15b) requires sqrt(V0) >= "
            f"2 ||P|| nu / (sigma (a-1) beta sqrt(lambda_min(P))) = {sqrtV0_min:.6g}, i.e. "
            f"V0 >= {sqrtV0_min**2:.6g}",
        ),
        "performance.V0",
    )
    if nu > 0 and normA == 0:
        raise InfeasibleDesign(
            "nu > 0 needs ||A|| > 0 (c2 of Lemma IV.1 divides by ||A||)",
            parameter="plant.A",
            rule="Lemma IV.1",
        )
    if nu == 0:
        c1 = c2 = 0.0
    else:
        c1 = 2.0 * normP / math.sqrt(lmP) * nu / math.sqrt(V0_val)
        c2 = W / (c * normA) * nu / math.sqrt(V0_val)
    lemma_ok = -w + W + c1 < 0
    record(
        Check(
            "lemma_IV2_derivative",
            "proof of Lemma IV.2(i)",
            -w + W + c1,
            0.0,
            "<",
            lemma_ok,
            f"-w + W + c1 = {-w + W + c1:.6g} is not negative (Lemma IV.2(i) needs it, which "
            "(15a)-(15b) ensure)",
        ),
        "performance.V0",
    )

    # --- Gamma1(1,1), T, T*, T_M ------------------------------------------------------
    k0 = bd.LemmaConstants(
        A=plant.A,
        n=n,
        beta=beta,
        W=W,
        w=w,
        theta=theta,
        c=c,
        c1=c1,
        c2=c2,
        normA=normA,
        nu=nu,
        V0=V0_val,
        T=1.0,
        pbar=int(pbar),
    )
    g1 = bd.gamma1(k0, 1.0, 1.0)
    record(
        Check(
            "gamma1_positive",
            "Lemma IV.2(i)",
            g1,
            0.0,
            ">",
            g1 > 0,
            f"Gamma1(1,1) = {g1:.6g} is not positive (Lemma IV.2(i))",
        ),
        "performance",
    )
    if T is not None and T_fraction is not None:
        raise InvalidExperiment("give at most one of `T` or `T_fraction`", parameter="channel.T")
    if T is None:
        T = (0.5 if T_fraction is None else float(T_fraction)) * g1
    if not (T > 0 and math.isfinite(T)):
        raise InvalidExperiment(
            f"`channel.T` must be positive and finite; got {T!r}", parameter="channel.T"
        )
    if not (isinstance(pbar, int | np.integer) and pbar >= 1):
        raise InvalidExperiment(
            f"`channel.pbar` must be an integer >= 1; got {pbar!r}", parameter="channel.pbar"
        )
    k = bd.LemmaConstants(
        A=plant.A,
        n=n,
        beta=beta,
        W=W,
        w=w,
        theta=theta,
        c=c,
        c1=c1,
        c2=c2,
        normA=normA,
        nu=nu,
        V0=V0_val,
        T=float(T),
        pbar=int(pbar),
    )
    t_star: float | None = None  # T* only enters Assumption (A); else computed on demand

    # --- initial condition ------------------------------------------------------------
    x0 = as_matrix(np.ravel(x0), "initial.x0", (1, n))[0]
    xhat0_v = (
        np.zeros(n) if xhat0 is None else as_matrix(np.ravel(xhat0), "initial.xhat0", (1, n))[0]
    )
    V_x0 = float(x0 @ P @ x0)
    if Vd0 is not None and Vd0_factor is not None:
        raise InvalidExperiment(
            "give at most one of `Vd0` or `Vd0_factor`", parameter="performance.Vd0"
        )
    Vd0_val = (
        float(Vd0) if Vd0 is not None else (1.1 if Vd0_factor is None else float(Vd0_factor)) * V_x0
    )
    if not (Vd0_val > 0 and math.isfinite(Vd0_val)):
        raise InfeasibleDesign(
            f"V_d(t0) = {Vd0_val:.6g} must be positive (x0 = 0 with Vd0_factor gives 0: "
            "give `performance.Vd0`)",
            parameter="performance.Vd0",
            rule="(7)",
        )
    record(
        Check(
            "V_x0_le_Vd0",
            "Theorems IV.3, IV.7, V.4",
            V_x0,
            Vd0_val,
            "<=",
            V_x0 <= Vd0_val,
            f"V(x(t0)) = {V_x0:.6g} exceeds V_d(t0) = {Vd0_val:.6g} (every theorem requires "
            "V(x(t0)) <= V_d(t0))",
        ),
        "performance.Vd0",
    )
    if Vd0_val < V0_val:
        record(
            Check(
                "Vd0_ge_V0",
                "(7)",
                Vd0_val,
                V0_val,
                ">=",
                False,
                f"V_d(t0) = {Vd0_val:.6g} is below V0 = {V0_val:.6g}: V_d of (7) would grow, "
                "and the proofs use V_d(t) >= V0",
            ),
            "performance.Vd0",
        )
    err0 = inf_norm(x0 - xhat0_v)
    if de0 is not None and de0_factor is not None:
        raise InvalidExperiment(
            "give at most one of `de0` or `de0_factor`", parameter="initial.de0"
        )
    de0_val = (
        float(de0) if de0 is not None else (2.0 if de0_factor is None else float(de0_factor)) * err0
    )
    if not (de0_val > 0 and math.isfinite(de0_val)):
        raise InfeasibleDesign(
            f"d_e(t0) = {de0_val:.6g} must be positive (x0 = xhat0 with de0_factor gives 0: "
            "give `initial.de0`)",
            parameter="initial.de0",
            rule="Section IV-A",
        )
    record(
        Check(
            "encoding_error_t0",
            "Section IV-A",
            err0,
            de0_val,
            "<=",
            err0 <= de0_val,
            f"||x(t0) - xhat(t0)||_inf = {err0:.6g} exceeds d_e(t0) = {de0_val:.6g} "
            "(the zoom-in stage starts with ||x_e(t0)||_inf <= d_e(t0))",
        ),
        "initial.de0",
    )
    b0 = V_x0 / Vd0_val
    eps0 = de0_val / (c * math.sqrt(Vd0_val))

    # --- T_M and the channel (Assumption (A)) -----------------------------------------
    if channel is None:
        channel = Instantaneous()
    if trigger == "delayed":
        t_star = bd.T_star(k)
        tm_cap = min(g1, T, t_star)
        T_M_val, T_M_rule = choose_T_M(
            k, T_M, b0=b0, eps0=eps0, t_star=t_star, delay_max=channel.delay(int(pbar))
        )
        okA = 0 <= T_M_val < tm_cap
        record(
            Check(
                "T_M_bound",
                "Assumption (A)",
                T_M_val,
                tm_cap,
                "<",
                okA,
                f"T_M = {T_M_val:.6g} breaks Assumption (A): T_M < min{{Gamma1(1,1), T, T*}} "
                f"= min{{{g1:.6g}, {T:.6g}, {t_star:.6g}}} = {tm_cap:.6g}",
            ),
            "channel.T_M",
        )
        delay_max = channel.delay(int(pbar))
        okD = channel.delay(1) >= 0 and delay_max <= T_M_val * (1 + 1e-12)
        record(
            Check(
                "delay_bound",
                "Assumption (A)",
                delay_max,
                T_M_val,
                "<=",
                okD,
                f"the channel's delay Delta(t, pbar) = {delay_max:.6g} s exceeds T_M = "
                f"{T_M_val:.6g} s (Assumption (A) requires Delta(t, pbar) <= T_M)",
            ),
            "channel.delay",
        )
    else:
        T_M_val, T_M_rule = 0.0, "none"
        inst = channel.instantaneous
        record(
            Check(
                "instantaneous",
                "Section IV",
                channel.delay(int(pbar)),
                0.0,
                "==",
                inst,
                f'trigger = "{trigger}" (Theorem {"IV.3" if trigger == "finite" else "IV.7"})'
                f" assumes instantaneous communication, but the channel has "
                f'Delta(t, pbar) = {channel.delay(int(pbar)):.6g} s; use trigger = "delayed" '
                "(Theorem V.4)",
            ),
            "channel.delay",
        )
    if trigger == "bounded":
        # (1 + GUARD) h_ch(t0) <= 2^pbar: the channel trigger (23) must not need more than
        # pbar bits at t0 (the post-transmission bound is guarded, coding.quantizer.GUARD)
        h0 = (1.0 + GUARD) * bd.h_ch(k, eps0, b0)
        need0 = bd.pk_lower(bd.post_condition(k, "bounded"), b0, eps0, GUARD)
        record(
            Check(
                "h_ch_t0",
                "Theorem IV.7",
                h0,
                2.0**pbar,
                "<=",
                need0 is not None and need0 <= pbar,
                f"`pbar` = {pbar} is too small: h_ch(t0) = {h0:.6g} exceeds 2**pbar = "
                f"{2.0**pbar:.6g} (Theorem IV.7 requires h_ch(t0) <= 2**pbar"
                + (f"; pbar >= {max(1, need0)} would do)" if need0 is not None else ")"),
            ),
            "channel.pbar",
        )
    if trigger == "delayed":
        bt0 = bd.btilde(k, T_M_val, b0, eps0)
        g1_0 = bd.gamma1(k, b0, eps0)
        record(
            Check(
                "btilde_t0",
                "proof of Theorem V.4(iii) at k = 0",
                bt0,
                1.0,
                "<=",
                bt0 <= 1.0,
                f"`channel.T_M` = {T_M_val:.6g} is too large for the initial uncertainty: "
                f"btilde(T_M, b(t0), eps(t0)) = {bt0:.6g} exceeds 1 with eps(t0) = {eps0:.6g} "
                "(the proof of Theorem V.4(iii) needs it <= 1 at k = 0; the largest T_M "
                f"that would do is Gamma1(b(t0), eps(t0)) = {g1_0:.6g})",
            ),
            "channel.T_M",
        )
        psi0 = math.ldexp(eps0 * (1.0 + GUARD), -pbar)  # ε(t0) after pbar bits, guarded
        hb = bd.hbar_ch(k, T_M_val, b0, eps0, psi0)
        need = bd.pk_lower(bd.post_condition(k, "delayed", T_M_val), b0, eps0, GUARD)
        if need is not None:
            need = max(1, need)  # smallest pbar that would do
        record(
            Check(
                "hbar_ch_t0",
                "Theorem V.4",
                hb,
                1.0,
                "<=",
                need is not None and need <= pbar,
                f"`pbar` = {pbar} is too small: hbar_ch(T_M, b(t0), eps(t0), eps(t0)/2**pbar) "
                f"= {hb:.6g} exceeds 1 (Theorem V.4 requires it <= 1"
                + (
                    f"; pbar >= {need} would do)"
                    if need is not None
                    else "; no pbar would do at this T_M: lower T_M)"
                ),
            ),
            "channel.pbar",
        )
    return Design(
        title=title,
        plant=plant,
        K=K,
        Q=Q,
        P=P,
        Abar=Abar,
        trigger=trigger,
        beta=beta,
        a=a,
        sigma=sigma,
        W=W,
        w=w,
        theta=theta,
        c=c,
        c1=c1,
        c2=c2,
        V0=V0_val,
        nu=nu,
        T=float(T),
        T_M=T_M_val,
        pbar=int(pbar),
        gamma1=g1,
        channel=channel,
        x0=x0,
        xhat0=xhat0_v,
        de0=de0_val,
        Vd0=Vd0_val,
        t0=float(t0),
        checks=tuple(checks),
        constants=k,
        t_star_value=t_star,
        T_M_rule=T_M_rule,
    )


def choose_T_M(
    k: bd.LemmaConstants,
    rule: float | TMRule,
    *,
    b0: float,
    eps0: float,
    t_star: float,
    delay_max: float,
) -> tuple[float, str]:
    """T_M for the delayed trigger (Theorem V.4), and a sentence saying how it was chosen.

    The conditions on T_M are Assumption (A), Δ(t, p̄) ≤ T_M < min{Γ1(1,1), T, T*}, and
    the two the design checks at t0: b̃(T_M, b(t0), ε(t0)) ≤ 1 (notes, item 1), which
    holds exactly for T_M ≤ Γ1(b(t0), ε(t0)), and h̄_ch(T_M, b(t0), ε(t0), ε(t0)/2^p̄) ≤ 1,
    which holds for T_M below Γ̃2(b(t0), ε(t0), ε(t0)/2^p̄) of (27). The feasible set is
    therefore [Δ(t, p̄), T_max) with T_max the least of those four bounds.

    * a number: that value (``"given"``), checked by the caller;
    * ``"paper"``: Section VI's 0.8 min{Γ1(1,1), T, T*}, feasible or not;
    * ``"auto"``: the paper's value when it meets every condition; else 0.8 T_max, raised
      to Δ(t, p̄) when the channel's delay exceeds that (the caller's checks then say
      whether anything is feasible at all).
    """
    g11 = bd.gamma1(k, 1.0, 1.0)
    cap = min(g11, k.T, t_star)
    paper = _SIM_TM_FACTOR * cap
    if not isinstance(rule, str):
        return float(rule), "given (channel.T_M)"
    if rule == "paper":
        return paper, "paper: 0.8 min{Gamma1(1,1), T, T*}"
    if rule != "auto":
        raise InvalidExperiment(
            f'`channel.T_M` must be a number, "auto" or "paper"; got {rule!r}',
            parameter="channel.T_M",
        )
    psi0 = math.ldexp(eps0 * (1.0 + GUARD), -k.pbar)  # ε(t0) after p̄ bits, guarded as checked
    broken = []
    if delay_max > paper * (1 + 1e-12):
        broken.append(f"Delta(t, pbar) = {delay_max:.6g} s > T_M")
    if bd.btilde(k, paper, b0, eps0) > 1.0:
        broken.append("btilde(T_M, b(t0), eps(t0)) > 1")
    need = bd.pk_lower(bd.post_condition(k, "delayed", paper), b0, eps0, GUARD)
    if need is None or need > k.pbar:  # the design's own hbar_ch_t0 check
        broken.append("hbar_ch(T_M, b(t0), eps(t0), eps(t0)/2**pbar) > 1")
    if not broken:
        return paper, "auto: the paper's 0.8 min{Gamma1(1,1), T, T*} (meets every condition)"
    t_max = min(cap, bd.gamma1(k, min(b0, 1.0), eps0), bd.gamma2_tilde(k, b0, eps0, psi0))
    value = _SIM_TM_FACTOR * t_max
    why = f"the paper's 0.8 min{{Gamma1(1,1), T, T*}} = {paper:.6g} s breaks " + " and ".join(
        broken
    )
    if delay_max > value:
        return delay_max, (
            f"auto: Delta(t, pbar) = {delay_max:.6g} s, the least T_M the channel allows "
            f"(0.8 x the largest feasible T_M {t_max:.6g} s is below it; {why})"
        )
    return value, f"auto: 0.8 x the largest feasible T_M {t_max:.6g} s ({why})"


def design_from_experiment(exp: Experiment, *, strict: bool = True) -> Design:
    """Build the :class:`Design` of an :class:`~bitrate_etc.experiment.Experiment`."""
    plant = Plant(np.asarray(exp.plant.A, dtype=float), np.asarray(exp.plant.B, dtype=float))
    ctl = exp.controller
    if ctl.K is not None:
        K = as_matrix(ctl.K, "controller.K", (plant.m, plant.n))
    elif ctl.poles is not None:
        poles: list[complex] = [
            complex(p[0], p[1]) if isinstance(p, list) else complex(p) for p in ctl.poles
        ]
        K = design_gain(plant, poles=poles)
    else:
        lq = ctl.lqr
        if lq is None:  # the schema guarantees one of the three
            raise InvalidExperiment("`controller` needs K, poles or lqr", parameter="controller")
        K = design_gain(
            plant,
            lqr=(
                as_matrix(lq.Q, "controller.lqr.Q", (plant.n, plant.n)),
                as_matrix(lq.R, "controller.lqr.R", (plant.m, plant.m)),
            ),
        )
    perf, ch, dist, init, sim = (
        exp.performance,
        exp.channel,
        exp.disturbance,
        exp.initial,
        exp.simulation,
    )
    channel: Channel
    if ch.rate_bps is not None:
        channel = RateLimited(rate_bps=ch.rate_bps, n=plant.n, latency=ch.latency)
    elif ch.delay == "T_M":
        channel = Instantaneous()  # replaced below once T_M is known
    elif float(ch.delay) > 0:
        channel = ConstantDelay(float(ch.delay))
    else:
        channel = Instantaneous()
    kwargs: dict[str, Any] = dict(
        x0=init.x0,
        xhat0=init.xhat0,
        de0=init.de0,
        de0_factor=init.de0_factor,
        t0=init.t0,
        beta=perf.beta,
        beta_fraction=perf.beta_fraction,
        a=perf.a,
        sigma=perf.sigma,
        V0=perf.V0,
        nu=dist.nu,
        Vd0=perf.Vd0,
        Vd0_factor=perf.Vd0_factor,
        pbar=ch.pbar,
        T=ch.T,
        T_fraction=ch.T_fraction,
        T_M=ch.T_M,
        trigger=sim.trigger,
        title=exp.title,
    )
    if ch.delay == "T_M":
        if sim.trigger != "delayed":
            raise InvalidExperiment(
                '`channel.delay = "T_M"` needs `simulation.trigger = "delayed"` (Theorem V.4)',
                parameter="channel.delay",
            )
        # T_M may be "auto": build once to learn it, then with the delay it implies
        probe = build_design(plant, K, perf.Q, channel=Instantaneous(), strict=strict, **kwargs)
        return build_design(
            plant, K, perf.Q, channel=ConstantDelay(probe.T_M), strict=strict, **kwargs
        )
    return build_design(plant, K, perf.Q, channel=channel, strict=strict, **kwargs)


def _modal_auto_T_M(exp: Experiment, strict: bool) -> Design:
    """``T_M = "auto"`` for the modal scheme: :func:`choose_T_M` with the modal constants
    and the modal ε(t0) (the modal bound of the initial box, larger than the hypercube's
    by up to κ(T)), so that the modal design's own checks on T_M hold; then the design
    with that T_M (and Δ_k = T_M where the channel says so)."""
    from .modal import modal_design

    at_zero = exp.with_updates({"channel.T_M": 0.0, "channel.delay": 0.0})
    probe = modal_design(design_from_experiment(at_zero, strict=False), strict=False)
    k = probe.constants
    sch = probe.coding
    eps0 = sch.numerator(sch.initial(probe.de0)) / (probe.c * math.sqrt(probe.Vd0))
    delay_max = 0.0 if exp.channel.delay == "T_M" else probe.channel.delay(probe.pbar)
    if exp.channel.rate_bps is None and exp.channel.delay != "T_M":
        delay_max = float(exp.channel.delay)
    T_M, why = choose_T_M(
        k, "auto", b0=probe.b0, eps0=eps0, t_star=bd.T_star(k), delay_max=delay_max
    )
    d = modal_design(
        design_from_experiment(exp.with_updates({"channel.T_M": T_M}), strict=strict),
        strict=strict,
    )
    return dataclasses.replace(d, T_M_rule=why.replace("auto:", "auto (modal constants):", 1))
