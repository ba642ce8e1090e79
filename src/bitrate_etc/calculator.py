"""The design calculator's parts: validation helpers, the quantities of Sections III to V,
and the paper's assumptions as a registry of small checks.

:func:`bitrate_etc.build.build_design` validates the inputs (:func:`validate`), derives
every quantity on demand from them (:class:`Quantities`, each property one equation of the
paper) and runs the registry :data:`PAPER_CHECKS` in order. A check reads the quantities
it needs, so a strict design stops at the first failed assumption before anything that
depends on it is computed. A coding scheme adds its own entries
(:data:`bitrate_etc.coding.modal.MODAL_CHECKS`).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from . import bounds as bd
from ._linalg import FloatArray, as_matrix, inf_norm, is_hurwitz, matrix_key, remember, two_norm
from .channel import Channel, Instantaneous
from .checks import Check, CheckEntry, t_m_cap_fix
from .coding.quantizer import GUARD
from .errors import InfeasibleDesign, InvalidExperiment
from .plant import Plant

__all__ = [
    "INITIAL_CHECKS",
    "KAPPA_P_MAX",
    "PAPER_CHECKS",
    "PLANT_CHECKS",
    "Inputs",
    "PlantParts",
    "Quantities",
    "validate",
]

#: The largest condition number of P the design accepts: beyond it the loop's quadratic
#: forms and ‖PBK‖ lose the precision the simulation needs (measured on random-plant
#: campaigns: the plant's x̂ = x − x_e and the decoder's drift apart by 1e-6 to 3e-4 at
#: κ(P) = 4e8 to 4e9, and encoder and decoder disagree at 1e14; docs/reliability.md).
KAPPA_P_MAX = 1e8


@dataclass(frozen=True)
class Inputs:
    """The validated inputs of :func:`~bitrate_etc.build.build_design`."""

    plant: Plant
    K: FloatArray
    Q: FloatArray  # symmetric (checked by ``Q_positive_definite``)
    x0: FloatArray
    xhat0: FloatArray
    beta: float | None
    beta_fraction: float | None
    a: float
    sigma: float
    V0: float | Literal["auto"]
    nu: float
    Vd0: float | None
    Vd0_factor: float | None
    de0: float | None
    de0_factor: float | None
    t0: float
    pbar: int
    T: float | None
    T_fraction: float | None
    T_M: Any
    channel: Channel
    trigger: str


def _exclusive(a: Any, b: Any, message: str, parameter: str) -> None:
    if a is not None and b is not None:
        raise InvalidExperiment(message, parameter=parameter)


def validate(plant: Any, K: Any, Q: Any, x0: Any, xhat0: Any, **kw: Any) -> Inputs:
    """The inputs as arrays of the right shapes, each scalar in its range (else
    :class:`~bitrate_etc.errors.InvalidExperiment` naming the key)."""
    plant = Plant.coerce(plant)
    n = plant.n
    K = as_matrix(K, "controller.K", (plant.m, n))
    Q = as_matrix(Q, "performance.Q", (n, n))
    x0 = as_matrix(np.ravel(x0), "initial.x0", (1, n))[0]
    xhat0 = np.zeros(n) if xhat0 is None else as_matrix(np.ravel(xhat0), "initial.xhat0", (1, n))[0]
    if (kw["beta"] is None) == (kw["beta_fraction"] is None):
        raise InvalidExperiment(
            "give exactly one of `beta` or `beta_fraction`", parameter="performance.beta"
        )
    if not kw["a"] > 1:
        raise InvalidExperiment(
            f"`performance.a` must exceed 1 (15a); got {kw['a']!r}", parameter="performance.a"
        )
    if not 0 < kw["sigma"] < 1:
        raise InvalidExperiment(
            f"`performance.sigma` must lie in (0, 1) (15b); got {kw['sigma']!r}",
            parameter="performance.sigma",
        )
    if not kw["nu"] >= 0:
        raise InvalidExperiment(
            f"`disturbance.nu` must be >= 0; got {kw['nu']!r}", parameter="disturbance.nu"
        )
    _exclusive(kw["T"], kw["T_fraction"], "give at most one of `T` or `T_fraction`", "channel.T")
    pbar = kw["pbar"]
    if not (isinstance(pbar, int | np.integer) and pbar >= 1):
        raise InvalidExperiment(
            f"`channel.pbar` must be an integer >= 1; got {pbar!r}", parameter="channel.pbar"
        )
    _exclusive(
        kw["Vd0"], kw["Vd0_factor"], "give at most one of `Vd0` or `Vd0_factor`", "performance.Vd0"
    )
    _exclusive(
        kw["de0"], kw["de0_factor"], "give at most one of `de0` or `de0_factor`", "initial.de0"
    )
    channel = Instantaneous() if kw["channel"] is None else kw["channel"]
    return Inputs(
        plant=plant,
        K=K,
        Q=Q,
        x0=x0,
        xhat0=xhat0,
        **{**kw, "pbar": int(pbar), "t0": float(kw["t0"]), "channel": channel},
    )


class Quantities:
    """Every quantity of the design, computed on first use from :class:`Inputs`.

    Each property is one equation of the paper; a property that cannot exist (no P
    without A + BK Hurwitz and Q > 0) is reached only after the check that guards it.
    """

    #: the properties that depend neither on the initial condition (x(t0), x̂(t0),
    #: V_d(t0), d_e(t0), t0) nor on the channel and T_M: the plant, the gain, Q and the
    #: performance parameters alone (:class:`PlantParts` keeps them between designs)
    PLANT_LEVEL = (
        "Abar", "Abar_eigs", "q_eigs", "Q", "P", "lamP", "beta", "normA", "c", "sqrtV0_min",
        "V0", "c1_c2", "g1", "T", "k", "T_star",
    )  # fmt: skip

    def __init__(self, inp: Inputs, choose_T_M: Callable[..., tuple[float, str]]) -> None:
        self.inp = inp
        self._choose_T_M = choose_T_M

    # --- the plant and the Lyapunov function (6)
    @cached_property
    def Abar(self) -> FloatArray:
        return self.inp.plant.A + self.inp.plant.B @ self.inp.K

    @cached_property
    def Abar_eigs(self) -> Any:
        """The eigenvalues of Ā = A + BK (what the checks report of it)."""
        return np.linalg.eigvals(self.Abar)

    @cached_property
    def q_eigs(self) -> FloatArray:
        Q = self.inp.Q
        out: FloatArray = np.asarray(np.linalg.eigvalsh(0.5 * (Q + Q.T)), dtype=float)
        return out

    @cached_property
    def Q(self) -> FloatArray:
        Q = self.inp.Q
        return 0.5 * (Q + Q.T)

    @cached_property
    def P(self) -> FloatArray:
        """P of (6): Āᵀ P + P Ā = −Q. scipy's warning for an eigenvalue pair of Ā summing to
        about 0 is not passed on: P_positive_definite and P_conditioning judge the P it
        returns, and say why."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            P = solve_continuous_lyapunov(self.Abar.T, -self.Q)
        return 0.5 * (P + P.T)

    @cached_property
    def lamP(self) -> tuple[float, float]:
        lam = np.linalg.eigvalsh(self.P)
        return float(lam[0]), float(lam[-1])

    @property
    def lmQ(self) -> float:
        return float(self.q_eigs[0])

    # --- β, W, w, θ, c (15a), Lemma IV.1
    @cached_property
    def beta(self) -> float:
        inp = self.inp
        beta = inp.beta
        if beta is None:
            beta = float(inp.beta_fraction) * self.lmQ / self.lamP[1]  # type: ignore[arg-type]
        if not (beta > 0 and math.isfinite(beta)):
            raise InvalidExperiment(
                f"`performance.beta` must be positive; got {beta!r}", parameter="performance.beta"
            )
        return beta

    @property
    def ratio(self) -> float:
        return self.lmQ / self.lamP[1]

    @property
    def W(self) -> float:
        """W = λm(Q)/λM(P) − aβ (15a)."""
        return self.ratio - self.inp.a * self.beta

    @property
    def w(self) -> float:
        return self.ratio - self.beta

    @cached_property
    def normA(self) -> float:
        return two_norm(self.inp.plant.A)

    @cached_property
    def c(self) -> float:
        """c = W √λm(P) / (2 √n ‖PBK‖) (Lemma IV.1)."""
        inp = self.inp
        normPBK = two_norm(self.P @ inp.plant.B @ inp.K)
        if normPBK == 0:
            raise InfeasibleDesign(
                "‖PBK‖ = 0: K = 0 leaves nothing to transmit",
                parameter="controller.K",
                rule="Lemma IV.1",
            )
        return self.W * math.sqrt(self.lamP[0]) / (2.0 * math.sqrt(inp.plant.n) * normPBK)

    # --- ν, V0 (15b), c1, c2
    @cached_property
    def sqrtV0_min(self) -> float:
        inp = self.inp
        normP = two_norm(self.P)
        return (
            2.0 * normP * inp.nu / (inp.sigma * (inp.a - 1.0) * self.beta * math.sqrt(self.lamP[0]))
        )

    @cached_property
    def V0(self) -> float:
        return self.sqrtV0_min**2 if self.inp.V0 == "auto" else float(self.inp.V0)

    @cached_property
    def c1_c2(self) -> tuple[float, float]:
        nu = self.inp.nu
        if nu > 0 and self.normA == 0:
            raise InfeasibleDesign(
                "nu > 0 needs ||A|| > 0 (c2 of Lemma IV.1 divides by ||A||)",
                parameter="plant.A",
                rule="Lemma IV.1",
            )
        if nu == 0:
            return 0.0, 0.0
        c1 = 2.0 * two_norm(self.P) / math.sqrt(self.lamP[0]) * nu / math.sqrt(self.V0)
        c2 = self.W / (self.c * self.normA) * nu / math.sqrt(self.V0)
        return c1, c2

    def constants(self, T: float) -> bd.LemmaConstants:
        """The constants of Lemma IV.1 with the design parameter T."""
        inp = self.inp
        c1, c2 = self.c1_c2
        return bd.LemmaConstants(
            A=inp.plant.A,
            n=inp.plant.n,
            beta=self.beta,
            W=self.W,
            w=self.w,
            theta=self.normA + self.beta / 2.0,
            c=self.c,
            c1=c1,
            c2=c2,
            normA=self.normA,
            nu=inp.nu,
            V0=self.V0,
            T=T,
            pbar=inp.pbar,
        )

    # --- Γ1(1,1), T (18), the constants k
    @cached_property
    def g1(self) -> float:
        return bd.gamma1(self.constants(1.0), 1.0, 1.0)

    @cached_property
    def T(self) -> float:
        inp = self.inp
        T = inp.T
        if T is None:
            T = (0.5 if inp.T_fraction is None else float(inp.T_fraction)) * self.g1
        if not (T > 0 and math.isfinite(T)):
            raise InvalidExperiment(
                f"`channel.T` must be positive and finite; got {T!r}", parameter="channel.T"
            )
        return float(T)

    @cached_property
    def k(self) -> bd.LemmaConstants:
        return self.constants(self.T)

    # --- the initial condition
    @cached_property
    def V_x0(self) -> float:
        x0 = self.inp.x0
        with np.errstate(over="ignore", invalid="ignore"):
            V = float(x0 @ self.P @ x0)
        if not math.isfinite(V):
            raise InfeasibleDesign(
                f"V(x(t0)) = x0' P x0 = {V:.6g} overflows binary64 (||x0||_inf = "
                f"{inf_norm(x0):.6g}, lambda_max(P) = {self.lamP[1]:.6g}): scale `initial.x0` "
                "(or the plant's units) down",
                parameter="initial.x0",
                rule="(6)",
            )
        return V

    @cached_property
    def Vd0(self) -> float:
        inp = self.inp
        if inp.Vd0 is not None:
            Vd0, key = float(inp.Vd0), "performance.Vd0"
        else:
            factor = 1.1 if inp.Vd0_factor is None else float(inp.Vd0_factor)
            Vd0, key = factor * self.V_x0, "performance.Vd0_factor"
            if self.V_x0 == 0.0:
                raise InfeasibleDesign(
                    "V_d(t0) = 0 (Vd0_factor V(x(t0))) must be positive (x0 = 0): give "
                    "`performance.Vd0`",
                    parameter="performance.Vd0",
                    rule="(7)",
                )
        if not (Vd0 > 0 and math.isfinite(Vd0)):
            raise InfeasibleDesign(
                f"V_d(t0) = {Vd0:.6g} must be positive and finite (`{key}` gives it; "
                f"V(x(t0)) = {self.V_x0:.6g}): lower `{key}`",
                parameter=key,
                rule="(7)",
            )
        return Vd0

    @cached_property
    def err0(self) -> float:
        return inf_norm(self.inp.x0 - self.inp.xhat0)

    @cached_property
    def de0(self) -> float:
        inp = self.inp
        if inp.de0 is not None:
            de0 = float(inp.de0)
        else:
            de0 = (2.0 if inp.de0_factor is None else float(inp.de0_factor)) * self.err0
            if self.err0 == 0.0:
                raise InfeasibleDesign(
                    "d_e(t0) = 0 (de0_factor ||x0 - xhat0||_inf) must be positive "
                    "(x0 = xhat0): give `initial.de0`",
                    parameter="initial.de0",
                    rule="Section IV-A",
                )
            if not math.isfinite(de0):
                raise InfeasibleDesign(
                    f"d_e(t0) = de0_factor ||x0 - xhat0||_inf = {de0:.6g} is beyond binary64 "
                    f"(||x0 - xhat0||_inf = {self.err0:.6g}): lower `initial.de0_factor`",
                    parameter="initial.de0_factor",
                    rule="Section IV-A",
                )
        if not (de0 > 0 and math.isfinite(de0)):
            raise InfeasibleDesign(
                f"d_e(t0) = {de0:.6g} must be positive and finite: give `initial.de0`",
                parameter="initial.de0",
                rule="Section IV-A",
            )
        return de0

    @property
    def b0(self) -> float:
        return self.V_x0 / self.Vd0

    @property
    def eps0(self) -> float:
        return self.de0 / (self.c * math.sqrt(self.Vd0))

    # --- T*, T_M (Assumption (A))
    @cached_property
    def T_star(self) -> float:
        return bd.T_star(self.k)

    @cached_property
    def T_M(self) -> tuple[float, str]:
        if self.inp.trigger != "delayed":
            return 0.0, "none"
        return self._choose_T_M(
            self.k,
            self.inp.T_M,
            b0=self.b0,
            eps0=self.eps0,
            t_star=self.T_star,
            delay_max=self.inp.channel.delay(self.inp.pbar),
        )


def _eigs_text(zs: Any) -> str:
    return ", ".join(f"{z.real:.6g}{z.imag:+.6g}j" for z in zs)


# ============================================================================ the checks


def stabilizable(q: Quantities) -> Check:
    bad = q.inp.plant.uncontrollable_unstable_modes()
    return Check(
        name="stabilizable",
        rule="Section II",
        value=float(len(bad)),
        limit=0.0,
        relation="==",
        ok=not bad,
        detail="(A, B) is not stabilizable: eigenvalue(s) "
        + _eigs_text(bad)
        + " with Re >= 0 fail the PBH rank test (Section II assumes (A, B) stabilizable)"
        if bad
        else "(A, B) stabilizable",
    )


def abar_hurwitz(q: Quantities) -> Check:
    eigs = q.Abar_eigs
    ok = is_hurwitz(q.Abar)
    return Check(
        name="Abar_hurwitz",
        rule="Section II",
        value=float(np.max(eigs.real)),
        limit=0.0,
        relation="<",
        ok=ok,
        detail=f"K does not stabilize: A + BK has eigenvalues {_eigs_text(eigs)} "
        "(Section II requires A + BK Hurwitz)"
        if not ok
        else "A + BK Hurwitz",
    )


def q_positive_definite(q: Quantities) -> Check:
    Q = q.inp.Q
    sym = bool(np.allclose(Q, Q.T, rtol=0, atol=1e-12 * max(1.0, float(np.abs(Q).max()))))
    lo = q.lmQ
    ok = sym and lo > 0
    if ok:
        detail = "Q symmetric positive definite"
    elif not sym:
        detail = "`performance.Q` is not symmetric"
    else:
        detail = (
            f"`performance.Q` is not positive definite: lambda_min(Q) = {lo:.6g} "
            "(the Lyapunov equation (6) needs Q symmetric positive definite)"
        )
    return Check(
        name="Q_positive_definite",
        rule="(6)",
        value=lo,
        limit=0.0,
        relation=">",
        ok=ok,
        detail=detail,
    )


def p_positive_definite(q: Quantities) -> Check:
    """P of (6) positive definite as computed: A + BK Hurwitz and Q positive definite make
    it so exactly, but a Lyapunov solve near a mode on the imaginary axis can lose it in
    binary64, and nothing of Lemma IV.1 (c, V0 of (15b): √λm(P)) exists without it."""
    lmP = q.lamP[0]
    return Check(
        name="P_positive_definite",
        rule="(6)",
        value=lmP,
        limit=0.0,
        relation=">",
        ok=lmP > 0.0,  # NaN is refused too
        detail=f"P of (6), solved in binary64, is not positive definite: lambda_min(P) = "
        f"{lmP:.3g}; A + BK has eigenvalues {_eigs_text(q.Abar_eigs)}, and one within "
        "rounding of "
        "the imaginary axis (a mode of A that B does not reach, or a gain that barely "
        "stabilizes it) leaves (6) without a positive definite solution in binary64",
    )


def p_conditioning(q: Quantities) -> Check:
    lmP, lMP = q.lamP
    kappa = lMP / lmP if lmP > 0 else math.inf
    return Check(
        name="P_conditioning",
        rule="binary64 precision (docs/numerics.md)",
        value=kappa,
        limit=KAPPA_P_MAX,
        relation="<=",
        ok=kappa <= KAPPA_P_MAX,
        detail=f"P of (6) has condition number lambda_M(P)/lambda_m(P) = {kappa:.3g} > "
        f"{KAPPA_P_MAX:.0e}: V = x'Px, its derivatives and c of Lemma IV.1 (here "
        "||PBK|| is huge) cannot be evaluated in binary64 to the precision the event "
        "detector certifies; a nearly uncontrollable (A, B) or a large gain K does this "
        "(try `controller.lqr` with a larger R, or fewer/closer poles)",
    )


def w_positive(q: Quantities) -> Check:
    W, a, beta = q.W, q.inp.a, q.beta
    return Check(
        name="W_positive",
        rule="(15a)",
        value=W,
        limit=0.0,
        relation=">",
        ok=W > 0,
        detail=f"W = lambda_min(Q)/lambda_max(P) - a*beta = {q.ratio:.6g} - {a:.6g}*{beta:.6g} = "
        f"{W:.6g} is not positive ((15a) requires W > 0: lower beta below "
        f"{q.ratio / a:.6g} or a)",
    )


def prop_III2_hypothesis(q: Quantities) -> Check:
    gap = float(np.min(np.linalg.eigvals(q.inp.plant.A).real)) + q.beta
    return Check(
        name="prop_III2_hypothesis",
        rule="Proposition III.2",
        value=gap,
        limit=0.0,
        relation=">=",
        ok=gap >= 0,
        detail=f"min Re eig(A + beta I) = {gap:.6g} < 0: Proposition III.2's necessary "
        "rate (tr A + n beta/2) log2 e assumes min Re eig(A + beta I) >= 0; the modes "
        "faster than -beta need no bits and the reported necessary rate is then only a "
        "lower bound of a lower bound (informational, not a design requirement)",
        binding=False,
    )


def v0_condition(q: Quantities) -> Check:
    nu, V0, lo = q.inp.nu, q.V0, q.sqrtV0_min
    q.c  # noqa: B018 (‖PBK‖ = 0 is refused before (15b) is judged)
    if not math.isfinite(V0):
        return Check(
            name="V0_condition",
            rule="(15b)",
            value=V0,
            limit=lo,
            relation=">=",
            ok=False,
            detail=f"V0 of (15b) is beyond binary64 for `disturbance.nu` = {nu:.6g} "
            f"(sqrt(V0) >= 2 ||P|| nu / (sigma (a-1) beta sqrt(lambda_min(P))) = {lo:.6g}): "
            "lower `disturbance.nu` (or scale the plant's units)",
        )
    ok = math.sqrt(V0) >= lo * (1.0 - 1e-12) and (nu == 0 or V0 > 0)
    return Check(
        name="V0_condition",
        rule="(15b)",
        value=math.sqrt(V0),
        limit=lo,
        relation=">=",
        ok=ok,
        detail=f"V0 = {V0:.6g} is too small for nu = {nu:.6g}: (15b) requires sqrt(V0) >= "
        f"2 ||P|| nu / (sigma (a-1) beta sqrt(lambda_min(P))) = {lo:.6g}, i.e. "
        f"V0 >= {lo**2:.6g}",
    )


def lemma_IV2_derivative(q: Quantities) -> Check:
    s = -q.w + q.W + q.c1_c2[0]
    return Check(
        name="lemma_IV2_derivative",
        rule="proof of Lemma IV.2(i)",
        value=s,
        limit=0.0,
        relation="<",
        ok=s < 0,
        detail=f"-w + W + c1 = {s:.6g} is not negative (Lemma IV.2(i) needs it, which "
        "(15a)-(15b) ensure)",
    )


def gamma1_positive(q: Quantities) -> Check:
    g1 = q.g1
    return Check(
        name="gamma1_positive",
        rule="Lemma IV.2(i)",
        value=g1,
        limit=0.0,
        relation=">",
        ok=g1 > 0,
        detail=f"Gamma1(1,1) = {g1:.6g} is not positive (Lemma IV.2(i))",
    )


def v_x0_le_Vd0(q: Quantities) -> Check:
    q.T  # noqa: B018 (T and p̄ are judged before the initial condition)
    V, Vd0 = q.V_x0, q.Vd0
    return Check(
        name="V_x0_le_Vd0",
        rule="Theorems IV.3, IV.7, V.4",
        value=V,
        limit=Vd0,
        relation="<=",
        ok=Vd0 >= V,
        detail=f"V(x(t0)) = {V:.6g} exceeds V_d(t0) = {Vd0:.6g} (every theorem requires "
        "V(x(t0)) <= V_d(t0))",
    )


def vd0_ge_V0(q: Quantities) -> Check | None:
    if q.Vd0 >= q.V0:
        return None  # recorded only when it fails
    return Check(
        name="Vd0_ge_V0",
        rule="(7)",
        value=q.Vd0,
        limit=q.V0,
        relation=">=",
        ok=False,
        detail=f"V_d(t0) = {q.Vd0:.6g} is below V0 = {q.V0:.6g}: V_d of (7) would grow, "
        "and the proofs use V_d(t) >= V0; give `performance.Vd0` >= "
        f"{q.V0:.6g} (or a `Vd0_factor` of at least {q.V0 / q.V_x0 if q.V_x0 > 0 else math.inf:.6g}"
        "), or lower `disturbance.nu` (V0 grows as nu^2)",
    )


def encoding_error_t0(q: Quantities) -> Check:
    err, de0 = q.err0, q.de0
    return Check(
        name="encoding_error_t0",
        rule="Section IV-A",
        value=err,
        limit=de0,
        relation="<=",
        ok=err <= de0,
        detail=f"||x(t0) - xhat(t0)||_inf = {err:.6g} exceeds d_e(t0) = {de0:.6g} "
        "(the zoom-in stage starts with ||x_e(t0)||_inf <= d_e(t0))",
    )


def t_m_bound(q: Quantities) -> Check:
    T_M = q.T_M[0]
    cap = min(q.g1, q.T, q.T_star)
    return Check(
        name="T_M_bound",
        rule="Assumption (A)",
        value=T_M,
        limit=cap,
        relation="<",
        ok=0 <= T_M < cap,
        detail=f"T_M = {T_M:.6g} breaks Assumption (A): T_M < min{{Gamma1(1,1), T, T*}} "
        f"= min{{{q.g1:.6g}, {q.T:.6g}, {q.T_star:.6g}}} = {cap:.6g}; "
        + t_m_cap_fix(q.g1, q.T, q.T_star, T_M, q.inp.T_M),
    )


def delay_bound(q: Quantities) -> Check:
    ch, T_M = q.inp.channel, q.T_M[0]
    delay_max = ch.delay(q.inp.pbar)
    return Check(
        name="delay_bound",
        rule="Assumption (A)",
        value=delay_max,
        limit=T_M,
        relation="<=",
        ok=ch.delay(1) >= 0 and delay_max <= T_M * (1 + 1e-12),
        detail=f"the channel's delay Delta(t, pbar) = {delay_max:.6g} s exceeds T_M = "
        f"{T_M:.6g} s (Assumption (A) requires Delta(t, pbar) <= T_M)",
    )


def instantaneous(q: Quantities) -> Check:
    inp = q.inp
    delay = inp.channel.delay(inp.pbar)
    theorem = "IV.3" if inp.trigger == "finite" else "IV.7"
    return Check(
        name="instantaneous",
        rule="Section IV",
        value=delay,
        limit=0.0,
        relation="==",
        ok=inp.channel.instantaneous,
        detail=f'trigger = "{inp.trigger}" (Theorem {theorem}) assumes instantaneous '
        f"communication, but the channel has Delta(t, pbar) = {delay:.6g} s; use "
        'trigger = "delayed" (Theorem V.4)',
    )


def h_ch_t0(q: Quantities) -> Check:
    """(1 + GUARD) h_ch(t0) ≤ 2^p̄: the channel trigger (23) must not need more than p̄ bits
    at t0 (the post-transmission bound is guarded, coding.quantizer.GUARD)."""
    k, pbar = q.k, q.inp.pbar
    h0 = (1.0 + GUARD) * bd.h_ch(k, q.eps0, q.b0)
    need0 = bd.pk_lower(bd.post_condition(k, "bounded"), q.b0, q.eps0, GUARD)
    return Check(
        name="h_ch_t0",
        rule="Theorem IV.7",
        value=h0,
        limit=2.0**pbar,
        relation="<=",
        ok=need0 is not None and need0 <= pbar,
        detail=f"`pbar` = {pbar} is too small: h_ch(t0) = {h0:.6g} exceeds 2**pbar = "
        f"{2.0**pbar:.6g} (Theorem IV.7 requires h_ch(t0) <= 2**pbar"
        + (f"; pbar >= {max(1, need0)} would do)" if need0 is not None else ")"),
    )


def btilde_t0(q: Quantities) -> Check:
    T_M = q.T_M[0]
    bt0 = bd.btilde(q.k, T_M, q.b0, q.eps0)
    g1_0 = bd.gamma1(q.k, q.b0, q.eps0)
    return Check(
        name="btilde_t0",
        rule="proof of Theorem V.4(iii) at k = 0",
        value=bt0,
        limit=1.0,
        relation="<=",
        ok=bt0 <= 1.0,
        detail=f"`channel.T_M` = {T_M:.6g} is too large for the initial uncertainty: "
        f"btilde(T_M, b(t0), eps(t0)) = {bt0:.6g} exceeds 1 with eps(t0) = {q.eps0:.6g} "
        "(the proof of Theorem V.4(iii) needs it <= 1 at k = 0; the largest T_M "
        f"that would do is Gamma1(b(t0), eps(t0)) = {g1_0:.6g})",
    )


def hbar_ch_t0(q: Quantities) -> Check:
    k, pbar, T_M = q.k, q.inp.pbar, q.T_M[0]
    psi0 = math.ldexp(q.eps0 * (1.0 + GUARD), -pbar)  # ε(t0) after pbar bits, guarded
    hb = bd.hbar_ch(k, T_M, q.b0, q.eps0, psi0)
    need = bd.pk_lower(bd.post_condition(k, "delayed", T_M), q.b0, q.eps0, GUARD)
    if need is not None:
        need = max(1, need)  # smallest pbar that would do
    return Check(
        name="hbar_ch_t0",
        rule="Theorem V.4",
        value=hb,
        limit=1.0,
        relation="<=",
        ok=need is not None and need <= pbar,
        detail=f"`pbar` = {pbar} is too small: hbar_ch(T_M, b(t0), eps(t0), eps(t0)/2**pbar) "
        f"= {hb:.6g} exceeds 1 (Theorem V.4 requires it <= 1"
        + (
            f"; pbar >= {need} would do)"
            if need is not None
            else "; no pbar would do at this T_M: lower T_M)"
        ),
    )


_INSTANT = frozenset({"finite", "bounded"})
_DELAYED = frozenset({"delayed"})

#: The paper's assumptions on the plant, the gain and the performance parameters (they read
#: only :attr:`Quantities.PLANT_LEVEL` and those inputs), in the order the calculator checks
#: them; :data:`INITIAL_CHECKS` follow.
PLANT_CHECKS: tuple[CheckEntry, ...] = (
    CheckEntry(stabilizable, "plant"),
    CheckEntry(abar_hurwitz, "controller.K", gate=True),
    CheckEntry(q_positive_definite, "performance.Q", gate=True),
    CheckEntry(p_positive_definite, "controller", gate=True),
    CheckEntry(p_conditioning, "controller"),
    CheckEntry(w_positive, "performance.beta", gate=True),
    CheckEntry(prop_III2_hypothesis, "plant.A"),
    CheckEntry(v0_condition, "performance.V0"),
    CheckEntry(lemma_IV2_derivative, "performance.V0"),
    CheckEntry(gamma1_positive, "performance"),
)

#: The paper's assumptions on the initial condition and the channel, checked after
#: :data:`PLANT_CHECKS`.
INITIAL_CHECKS: tuple[CheckEntry, ...] = (
    CheckEntry(v_x0_le_Vd0, "performance.Vd0"),
    CheckEntry(vd0_ge_V0, "performance.Vd0"),
    CheckEntry(encoding_error_t0, "initial.de0"),
    CheckEntry(t_m_bound, "channel.T_M", _DELAYED),
    CheckEntry(delay_bound, "channel.delay", _DELAYED),
    CheckEntry(instantaneous, "channel.delay", _INSTANT),
    CheckEntry(h_ch_t0, "channel.pbar", frozenset({"bounded"})),
    CheckEntry(btilde_t0, "channel.T_M", _DELAYED),
    CheckEntry(hbar_ch_t0, "channel.pbar", _DELAYED),
)

#: The paper's assumptions, in the order the calculator checks them.
PAPER_CHECKS: tuple[CheckEntry, ...] = PLANT_CHECKS + INITIAL_CHECKS


class PlantParts:
    """What a caller that builds many designs of one plant keeps between them: the values
    of :attr:`Quantities.PLANT_LEVEL` and the results of :data:`PLANT_CHECKS`, which do not
    depend on the initial condition or the channel (an ensemble over x(t0), a sweep of
    the delay).

    The caller owns it and passes it to :func:`~bitrate_etc.build.build_design` (or
    :func:`~bitrate_etc.build.design_from_experiment`); an entry is keyed by every input
    those quantities and checks read (A, B, K, Q, β or its fraction, a, σ, V0, ν, p̄, T or
    its fraction), the checks that apply to the trigger (all of them, for every trigger)
    and the strictness they ran with: the designs of one plant under every trigger and
    scheme share one entry. At most ``size`` entries are kept; once full, the oldest goes
    (:func:`~bitrate_etc._linalg.remember`). Only the parts of a design that was built are
    kept.
    """

    def __init__(self, size: int = 16) -> None:
        self._size = size
        self._parts: dict[bytes, tuple[dict[str, Any], tuple[Check, ...]]] = {}

    @staticmethod
    def key(inp: Inputs, trigger: str, strict: bool) -> bytes:
        """The key of ``inp``'s plant-level part."""
        applies = tuple(i for i, e in enumerate(PLANT_CHECKS) if trigger in e.triggers)
        scalars = (
            inp.beta, inp.beta_fraction, inp.a, inp.sigma, inp.V0, inp.nu, inp.pbar, inp.T,
            inp.T_fraction, applies, strict,
        )  # fmt: skip
        mats = (inp.plant.A, inp.plant.B, inp.K, inp.Q)
        return b"|".join(matrix_key(M) for M in mats) + repr(scalars).encode()

    def seed(self, q: Quantities, trigger: str, strict: bool) -> tuple[Check, ...] | None:
        """Give ``q`` the kept plant-level values of its inputs and return the kept results
        of :data:`PLANT_CHECKS`; ``None`` where nothing is kept for them."""
        hit = self._parts.get(self.key(q.inp, trigger, strict))
        if hit is None:
            return None
        values, checks = hit
        plant_A = q.inp.plant.A
        for name, v in values.items():  # every design its own arrays
            if isinstance(v, np.ndarray):
                v = v.copy()
            elif isinstance(v, bd.LemmaConstants):
                v = dataclasses.replace(v, A=plant_A)
            q.__dict__[name] = v
        return checks

    def keep(self, q: Quantities, trigger: str, strict: bool, checks: Sequence[Check]) -> None:
        """Keep the plant-level values ``q`` computed and the results ``checks`` of
        :data:`PLANT_CHECKS` (after a design of ``q`` was built)."""
        kept = {
            name: (v.copy() if isinstance(v, np.ndarray) else v)
            for name in q.PLANT_LEVEL
            if (v := q.__dict__.get(name)) is not None
        }
        key = self.key(q.inp, trigger, strict)
        remember(self._parts, key, lambda: (kept, tuple(checks)), self._size)
