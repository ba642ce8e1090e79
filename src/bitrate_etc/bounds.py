"""The functions of the paper that bound the performance ratio and the channel trigger.

Every function cites the equation it implements. All of them take a
:class:`LemmaConstants` ``k`` (the constants of Lemma IV.1, built by the design) first.
Symbols follow the paper: ``btilde`` is b̃ of (16), ``gamma1`` is Γ1 of (17), ``rho_T``
is ρ_T of (18), ``h_ch`` is (21), ``hbar_ch`` is h̄_ch of (22), ``gamma2`` is Γ2 of
Lemma IV.6, ``gamma2_tilde`` is Γ̃2 of (27), ``phi`` is φ of the proof of Theorem IV.7,
and ``T_star`` is T* of Section V.

The first-crossing times (Γ1, Γ2, Γ̃2, T*) are found by bracketing, then root finding,
to 1e-12 relative. Γ1 uses the structure proved in Lemma V.2:
f1 - f2 decreases, then increases, so its first zero after the turning point is the only
one. For h̄_ch (not monotone in general, because ‖e^{Aτ}‖∞ need not be) the bracket is
scanned on a sub-grid before the root is refined, and the first sign change is taken.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._linalg import FloatArray, factorization

__all__ = [
    "NU_TERM_MAX",
    "LemmaConstants",
    "PostCondition",
    "T_star",
    "alpha",
    "btilde",
    "btilde_coefficients",
    "dbtilde_dtau",
    "expA_inf",
    "expm1_over",
    "gamma1",
    "gamma2",
    "gamma2_tilde",
    "h_ch",
    "hbar_ch",
    "nu_term",
    "nu_term_end",
    "phi",
    "pk_lower",
    "post_condition",
    "rho_T",
    "smallest_power_of_two",
]

_RTOL = 1e-13
_TAU_MAX = 1e6


def _brentq(f: Callable[[float], float], a: float, b: float, **options: Any) -> float:
    """:func:`scipy.optimize.brentq`, imported at its first call (``import scipy.optimize``
    takes about 0.25 s, which ``import bitrate_etc`` does not pay)."""
    from scipy.optimize import brentq

    return float(brentq(f, a, b, **options))


@dataclass(frozen=True, eq=False)
class LemmaConstants:
    """The constants of Lemma IV.1 and the design parameters the bounds need.

    Attributes
    ----------
    A : the plant matrix (for ‖e^{Aτ}‖∞ in (12a), (22)).
    n : state dimension.
    beta : the convergence rate β of (7).
    W : λm(Q)/λM(P) − aβ of (15a).
    w : λm(Q)/λM(P) − β (Lemma IV.1).
    theta : ‖A‖₂ + β/2 (Lemma IV.1).
    c, c1, c2 : Lemma IV.1.
    normA : ‖A‖₂.
    nu : the disturbance bound ν of (3).
    V0 : the steady-state value of V_d in (7).
    T : the design parameter of (18).
    pbar : at most n·p̄ bits per transmission.
    """

    A: FloatArray
    n: int
    beta: float
    W: float
    w: float
    theta: float
    c: float
    c1: float
    c2: float
    normA: float
    nu: float
    V0: float
    T: float
    pbar: int
    #: the growth factor of the ε numerator in place of ‖e^{Aτ}‖∞ (the modal scheme's
    #: max_g ‖e^{J_g τ}‖₂ of modal_form(A), memoized by the scheme); a function of A alone,
    #: as :func:`T_star` relies on; ``None``: the paper's ‖e^{Aτ}‖∞, from the factorization
    #: of A (:func:`bitrate_etc._linalg.factorization`)
    growth: Callable[[float], float] | None = field(default=None, repr=False, compare=False)

    @property
    def c3(self) -> float:
        """Minus the coefficient of b0 in ρ_T of (18): (w+θ) / (W (e^{(w+θ)T} − 1))."""
        return (self.w + self.theta) / (self.W * math.expm1((self.w + self.theta) * self.T))

    @functools.cached_property
    def theta_bar(self) -> float:
        """θ̄ = ‖A‖∞ + β/2 (Section V, before Corollary V.6); computed once per record."""
        return float(np.max(np.sum(np.abs(self.A), axis=1))) + self.beta / 2.0


def expm1_over(rate: float, tau: float) -> float:
    """(e^{rate τ} − 1) / rate, with its limit τ at rate = 0 (and where rate τ is below
    any rounding: a subnormal product would give 0 / rate)."""
    if abs(rate * tau) < 1e-300:
        return tau
    try:
        return math.expm1(rate * tau) / rate
    except OverflowError:  # only for rate τ > 709: the quotient is beyond binary64
        return math.inf


#: The largest ν-term of the common bound (12a) (or of a modal block) that a run follows:
#: the bound enters the trigger's certificate as d_e √V_d (√V_d up to 2^512) and the modal
#: ‖d‖₂ squares it; 2^500 keeps both within binary64 (2^1024). Beyond, the finite trigger's
#: 0 · (d_e √V_d) was 0 · inf = NaN, which the certificate refuses: a spurious event (at
#: V/V_d = 4e-12 on a campaign plant, then a packet of p_k = 1003 bits per coordinate). A
#: packet after it needs about 500 − log2(c √V_d) bits per coordinate.
NU_TERM_MAX = 2.0**500


#: rate τ beyond which :func:`nu_term` is formed in the log domain
NU_LOG_DOMAIN = 700.0


def nu_term(nu: float, rate: float, tau: float) -> float:
    """ν (e^{rate τ} − 1) / rate = ν ∫₀^τ e^{rate s} ds, the disturbance's part of the
    common bound (12a) (rate ‖A‖₂) and of the modal block bounds (rate μ_g); 0 for ν = 0,
    ``inf`` beyond binary64 (never raised: :func:`nu_term_end` is where a run stops).
    Past rate τ = 700 (e^{rate τ} − 1 = e^{rate τ} to rounding) it is formed in the log
    domain, so that a tiny ν times a huge e^{rate τ} does not overflow on the way."""
    if not nu:
        return 0.0
    x = rate * tau
    if x <= NU_LOG_DOMAIN:
        return nu * expm1_over(rate, tau)
    try:
        return math.exp(x + math.log(nu) - math.log(rate))
    except OverflowError:  # the term itself is beyond binary64
        return math.inf


def nu_term_end(nu: float, rate: float) -> float:
    """The τ at which :func:`nu_term` reaches :data:`NU_TERM_MAX` (``inf``: never; ν = 0,
    or a stable rate whose limit ν / |rate| stays below it), in the log domain so that
    nothing overflows: e^{rate τ} = 1 + q with q = NU_TERM_MAX · rate / ν."""
    if not nu or not math.isfinite(rate):
        return math.inf if not nu else 0.0
    if rate == 0.0:
        return NU_TERM_MAX / nu
    if rate < 0.0:  # the term tends to ν / |rate|
        if nu / -rate <= NU_TERM_MAX:
            return math.inf
        y = math.exp(math.log(NU_TERM_MAX) + math.log(-rate) - math.log(nu))  # in (0, 1)
        # below 1e-12, log1p(−y)/rate = (NU_TERM_MAX/ν)(1 + y/2 + …): the linear limit
        return NU_TERM_MAX / nu if y < 1e-12 else math.log1p(-y) / rate
    log_q = math.log(NU_TERM_MAX) + math.log(rate) - math.log(nu)
    # log(1 + q) = log q + log1p(1/q), without forming q when it is huge
    log1p_q = log_q + math.log1p(math.exp(-log_q)) if log_q > 0.0 else math.log1p(math.exp(log_q))
    return log1p_q / rate


def expA_inf(k: LemmaConstants, tau: float) -> float:
    """‖e^{Aτ}‖∞, the growth factor of the hypercube bound in (12a) (or the scheme's
    :attr:`LemmaConstants.growth`)."""
    g = k.growth
    if g is not None:
        return float(g(tau))
    return float(factorization(k.A).expm_inf(tau))


def btilde_coefficients(k: LemmaConstants, tau: float) -> tuple[float, float, float]:
    """Coefficients (a_b, a_ε, a_0) with b̃(τ, b0, ε0) = a_b b0 + a_ε ε0 + a_0, from (16).

    b̃ = f1 / f2 is affine in (b0, ε0) for fixed τ; every trigger of the paper is then an
    affine condition on (b(t), ε(t)), which the event detector exploits.
    """
    w, theta, W = k.w, k.theta, k.W
    emw = math.exp(-w * tau)
    a_b = emw
    # W/(w+θ) (e^{(w+θ)τ} − 1) e^{−wτ} = W/(w+θ) (e^{θτ} − e^{−wτ})
    a_eps = W * emw * expm1_over(w + theta, tau)
    a_0 = emw * ((k.c1 - k.c2) * expm1_over(w, tau) + k.c2 * expm1_over(w + k.normA, tau))
    return a_b, a_eps, a_0


def btilde(k: LemmaConstants, tau: float, b0: float, eps0: float) -> float:
    """b̃(τ, b0, ε0) = f1(τ, b0, ε0) / f2(τ) of (16) (Lemma IV.1): b(t_k + τ) ≤ b̃.

    ``inf`` where the exponentials overflow (τ far beyond any crossing).
    """
    try:
        a_b, a_eps, a_0 = btilde_coefficients(k, tau)
        if math.isfinite(a_eps) and math.isfinite(a_0):
            return a_b * b0 + a_eps * eps0 + a_0
    except OverflowError:
        pass
    # Far out (e^{(w+θ)τ} overflows): the same terms, rearranged so that a tiny ε0 times
    # a huge e^{θτ} is formed in log space (its crossing may lie out there).
    try:
        emw = math.exp(-k.w * tau)
        grow = math.exp(k.theta * tau + math.log(eps0)) if eps0 > 0 else 0.0
        eps_term = k.W * (grow - eps0 * emw) / (k.w + k.theta)
        a_0 = (k.c1 - k.c2) * (-math.expm1(-k.w * tau)) / k.w
        if k.c2:
            a_0 += k.c2 * (math.exp(k.normA * tau) - emw) / (k.w + k.normA)
    except OverflowError:
        return math.inf
    return emw * b0 + eps_term + a_0


def dbtilde_dtau(k: LemmaConstants, tau: float, b0: float, eps0: float) -> float:
    """db̃/dτ of the comparison system (32): −w b̃ + W ε0 e^{θτ} + c1 + c2 (e^{‖A‖τ} − 1)."""
    try:
        grow = math.exp(k.theta * tau + math.log(eps0)) if eps0 > 0 else 0.0
        return (
            -k.w * btilde(k, tau, b0, eps0) + k.W * grow + k.c1 + k.c2 * math.expm1(k.normA * tau)
        )
    except OverflowError:
        return math.inf


def rho_T(k: LemmaConstants, b0: float) -> float:
    """ρ_T(b0) = (w+θ)(1 − b0) / (W (e^{(w+θ)T} − 1)) + 1, eq. (18).

    Decreasing in b0; ≥ 1 on [0, 1] and negative for b0 > 1 + 1/c3 (notes, item 2).
    """
    return k.c3 * (1.0 - b0) + 1.0


def h_ch(k: LemmaConstants, eps: float, b: float) -> float:
    """The channel-trigger function h_ch = ε / ρ_T(b), eq. (21); +inf where ρ_T(b) ≤ 0."""
    r = rho_T(k, b)
    return eps / r if r > 0 else math.inf


def alpha(k: LemmaConstants, tau: float) -> float:
    """α(τ) = ν (e^{‖A‖τ} − 1) / (c ‖A‖ √V0) of Corollary V.6 (0 without disturbance)."""
    if k.nu == 0.0:
        return 0.0
    return k.nu * expm1_over(k.normA, tau) / (k.c * math.sqrt(k.V0))


def hbar_ch(k: LemmaConstants, tau: float, b0: float, eps0: float, psi0: float) -> float:
    """h̄_ch(τ, b0, ε0, ψ0) of (22) (Lemma IV.6): h_ch(t_k + τ) ≤ h̄_ch.

    ``+inf`` where ρ_T(b̃(τ, b0, ε0)) ≤ 0: the bound is only meaningful while b̃ ≤ 1
    (notes, item 2), and beyond that point the channel trigger has certainly fired.
    """
    r = rho_T(k, btilde(k, tau, b0, eps0))
    num = expA_inf(k, tau) * math.exp(k.beta * tau / 2.0) * psi0 + alpha(k, tau)
    return num / r if r > 0 else math.inf


def phi(k: LemmaConstants, tau: float, phi0: float) -> float:
    """φ(τ, φ0) = ‖e^{Aτ}‖∞ e^{βτ/2} φ1(τ, φ0) + φ2(τ), proof of Theorem IV.7.

    φ1(τ, φ0) = φ0 + φ0 ρ_T(0) c3 [W ρ_T(0)/θ (e^{θτ} − 1) + c2/‖A‖ (e^{‖A‖τ} − 1)
    + (c1 − c2) τ]; φ2(τ) = ν (e^{‖A‖τ} − 1) / (c ‖A‖ ρ_T(b̃(τ, 1, 1)) √V0) (+inf where
    ρ_T(b̃(τ,1,1)) ≤ 0). Upper bound (25) on h̄_ch.
    """
    try:
        return _phi(k, tau, phi0)
    except OverflowError:  # e^{θτ}, e^{βτ/2} beyond binary64: far past the crossing
        return math.inf


def _phi(k: LemmaConstants, tau: float, phi0: float) -> float:
    r0 = rho_T(k, 0.0)
    bracket = (
        k.W * r0 * expm1_over(k.theta, tau)
        + (k.c2 * expm1_over(k.normA, tau) if k.c2 else 0.0)
        + (k.c1 - k.c2) * tau
    )
    phi1 = phi0 + phi0 * r0 * k.c3 * bracket
    if not math.isfinite(phi1):  # e^{θτ} beyond binary64, and e^{Aτ} grows no slower
        return math.inf
    if k.nu == 0.0:
        phi2 = 0.0
    else:
        r = rho_T(k, btilde(k, tau, 1.0, 1.0))
        phi2 = alpha(k, tau) / r if r > 0 else math.inf
    with np.errstate(over="ignore", invalid="ignore"):
        growth = expA_inf(k, tau)
    if not math.isfinite(growth):
        return math.inf
    return growth * math.exp(k.beta * tau / 2.0) * phi1 + phi2


# --------------------------------------------------------------------------- crossings


def _refine(f: Callable[[float], float], lo: float, hi: float) -> float:
    """Smallest root of f in [lo, hi] given f(lo) < 0 <= f(hi); f may be +inf to the right."""
    # bisect until f(hi) is finite so that brentq can be used
    for _ in range(200):
        if math.isfinite(f(hi)):
            break
        mid = 0.5 * (lo + hi)
        if f(mid) >= 0:
            hi = mid
        else:
            lo = mid
        if hi - lo <= _RTOL * hi:
            return hi
    if f(hi) == 0.0:
        return hi
    return float(_brentq(f, lo, hi, xtol=1e-300 + 1e-15 * abs(hi), rtol=_RTOL, maxiter=500))


def _first_crossing(f: Callable[[float], float], *, start: float, subgrid: int = 0) -> float:
    """First τ ≥ 0 with f(τ) ≥ 0, given f(0) < 0 (``inf`` if none below 1e6).

    The bracket is found by doubling from ``start``; with ``subgrid`` > 0 each doubling
    interval is sampled at ``subgrid`` points so that an early, narrow crossing is not
    skipped when f is not known to be monotone.
    """
    lo, hi = 0.0, start
    while hi <= _TAU_MAX:
        if subgrid:
            pts = np.linspace(lo, hi, subgrid + 1)[1:]
            prev = lo
            for p in pts:
                if f(float(p)) >= 0:
                    return _refine(f, prev, float(p))
                prev = float(p)
        elif f(hi) >= 0:
            return _refine(f, lo, hi)
        lo, hi = hi, 2.0 * hi
    return math.inf


def gamma1(k: LemmaConstants, b0: float, eps0: float) -> float:
    """Γ1(b0, ε0) = min{τ ≥ 0 : b̃(τ, b0, ε0) = 1, db̃/dτ ≥ 0}, eq. (17).

    Lower bound on the time b takes from b0 to 1 with ε(t_k) = ε0 (Lemmas IV.1, IV.2).
    ``inf`` when b̃ never reaches 1; 0 when b0 ≥ 1 and b̃ is not decreasing at 0
    (b0 > 1 is outside the lemma: 0 is returned, the conservative answer).

    Lemma V.2's proof: (f1 − f2)' e^{−wτ} = W ε0 e^{θτ} + c2 e^{‖A‖τ} + c1 − c2 − w is
    increasing, so f1 − f2 decreases until its unique turning point τ1, then increases.
    """
    s0 = k.W * eps0 + k.c1 - k.w  # (f1 - f2)'(0)
    if b0 >= 1.0:
        if b0 > 1.0 or s0 >= 0.0:
            return 0.0
    elif b0 < 0.0 or eps0 < 0.0:
        raise ValueError(f"gamma1 needs b0 >= 0 and eps0 >= 0; got b0 = {b0!r}, eps0 = {eps0!r}")

    def s(tau: float) -> float:
        try:
            return (
                k.W * eps0 * math.exp(k.theta * tau)
                + k.c2 * math.exp(k.normA * tau)
                + k.c1
                - k.c2
                - k.w
            )
        except OverflowError:
            return math.inf

    if s0 >= 0.0:
        tau1 = 0.0
    else:
        if eps0 == 0.0 and k.c2 == 0.0:
            return math.inf  # s is constant and negative: b̃ decreases for ever
        hi = 1.0 / k.theta
        while s(hi) < 0.0:
            hi *= 2.0
            if hi > _TAU_MAX:
                return math.inf
        tau1 = float(_brentq(s, 0.0, hi, xtol=1e-15 * hi, rtol=_RTOL))

    def g(tau: float) -> float:
        return btilde(k, tau, b0, eps0) - 1.0

    lo = tau1
    if g(lo) >= 0.0:  # only possible with b0 < 1 and s0 >= 0 -> lo = 0 and g(0) < 0
        return lo
    hi = max(2.0 * lo, lo + 1.0 / (k.theta + k.w))
    while g(hi) < 0.0:
        lo, hi = hi, 2.0 * hi
        if hi > _TAU_MAX:
            return math.inf
    return float(_brentq(g, lo, hi, xtol=1e-15 * hi, rtol=_RTOL, maxiter=500))


def _hbar_crossing(k: LemmaConstants, b0: float, eps0: float, psi0: float, level: float) -> float:
    def f(tau: float) -> float:
        r = rho_T(k, btilde(k, tau, b0, eps0))
        if r <= 0.0:
            return math.inf
        num = expA_inf(k, tau) * math.exp(k.beta * tau / 2.0) * psi0 + alpha(k, tau)
        return num - level * r

    if f(0.0) >= 0.0:
        return 0.0
    g1 = gamma1(k, min(b0, 1.0), eps0)
    start = min(g1, k.T) if math.isfinite(g1) else k.T
    return _first_crossing(f, start=max(start, 1e-12), subgrid=16)


def gamma2(k: LemmaConstants, b0: float, eps0: float, psi0: float) -> float:
    """Γ2(b0, ε0, ψ0) = min{τ ≥ 0 : h̄_ch(τ, b0, ε0, ψ0) / 2^p̄ = 1} (Lemma IV.6)."""
    return _hbar_crossing(k, b0, eps0, psi0, float(2.0**k.pbar))


def gamma2_tilde(k: LemmaConstants, b0: float, eps0: float, psi0: float) -> float:
    """Γ̃2(b0, ε0, ψ0) = min{τ ≥ 0 : h̄_ch(τ, b0, ε0, ψ0) = 1}, eq. (27)."""
    return _hbar_crossing(k, b0, eps0, psi0, 1.0)


def T_star(k: LemmaConstants) -> float:
    """T* = min{τ ≥ 0 : φ(τ, 1/2^p̄) = 1} (Section V, before Assumption (A)).

    A root search over φ: kept with the factorization of A (its
    :meth:`~bitrate_etc._linalg.Factorization.slot`, keyed by the other constants and by
    whether a scheme's ``growth`` replaces ‖e^{Aτ}‖∞, which is a function of A alone), so
    the designs of one plant that differ only in x(t0) (an ensemble, a sweep over x0), and
    a modal design's probe, checks and final build, find it once."""
    rest = [getattr(k, f.name) for f in dataclasses.fields(k) if f.name not in ("A", "growth")]
    key = ("T_star", k.growth is not None, *rest)
    value: float = factorization(k.A).slot(key, lambda: _T_star(k))
    return value


def _T_star(k: LemmaConstants) -> float:
    phi0 = 2.0 ** (-k.pbar)

    def f(tau: float) -> float:
        return phi(k, tau, phi0) - 1.0

    if f(0.0) >= 0.0:
        return 0.0
    g1 = gamma1(k, 1.0, 1.0)
    start = min(g1, k.T) if math.isfinite(g1) else k.T
    return _first_crossing(f, start=start, subgrid=16)


# --------------------------------------------------------------------- bits per transmission


def smallest_power_of_two(x: float, y: float) -> int:
    """The smallest integer p with x ≤ 2^p · y (x, y > 0), decided exactly.

    From the binary exponents and mantissas of x and y (``math.frexp``), so there is no
    rounding and no overflow: this is ⌈log2(x / y)⌉ without its rounding trap at the
    crossings (notes, item 3), for any finite x, y > 0.
    """
    if not (x > 0.0 and y > 0.0) or not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"smallest_power_of_two needs finite x, y > 0; got {x!r}, {y!r}")
    # x = m_x 2^e_x, y = m_y 2^e_y with m in [1/2, 1): x <= 2^p y  <=>  m_x / m_y <= 2^(p + e_y
    # - e_x), and m_x / m_y lies in (1/2, 2): exact, and no power of two is ever formed
    mx, ex = math.frexp(x)
    my, ey = math.frexp(y)
    return ex - ey + (1 if mx > my else 0)


@dataclass(frozen=True)
class PostCondition:
    """The post-transmission condition of a trigger: ``weight * ψ ≤ room(b, ε)``.

    ψ is ε(t_k) just after the transmission (for the hypercube (1 + GUARD) ε(t_k^-) / 2^p),
    b and ε are b(t_k), ε(t_k^-); ``room`` is affine in (b, ε):
    ``room = room_b b + room_eps ε + room_0``.

    * finite, (20): ψ ≤ 1;
    * bounded, (24): ψ ≤ ρ_T(b);
    * delayed, (29): ‖e^{A T_M}‖∞ e^{β T_M/2} ψ + α(T_M) ≤ ρ_T(b̃(T_M, b, ε)), i.e.
      h̄_ch(T_M, b, ε, ψ) ≤ 1 of (22).

    It is the one coding of these inequalities: the lower bounds p̲_k (the fewest bits
    meeting it), the channel triggers (23) and (28) (it can no longer be met with n·p̄
    bits) and the design's checks at t0 all derive from it.
    """

    weight: float
    room_b: float
    room_eps: float
    room_0: float

    def room(self, b: float, eps: float) -> float:
        """The right side ρ(b, ε); no ψ ≥ 0 meets the condition where it is not positive."""
        return self.room_b * b + self.room_eps * eps + self.room_0

    def holds(self, psi: float, b: float, eps: float) -> bool:
        return self.weight * psi <= self.room(b, eps)


def post_condition(
    k: LemmaConstants, trigger: str, T_M: float = 0.0, growth: float | None = None
) -> PostCondition:
    """The :class:`PostCondition` of ``trigger`` ("finite", "bounded" or "delayed").

    ``growth`` replaces ‖e^{A T_M}‖∞ in the delayed weight (a coding scheme that folds its
    own growth over T_M into ψ passes 1.0).
    """
    if trigger == "finite":
        return PostCondition(1.0, 0.0, 0.0, 1.0)
    c3 = k.c3
    if trigger == "bounded":  # ρ_T(b) = c3 (1 − b) + 1
        return PostCondition(1.0, -c3, 0.0, c3 + 1.0)
    if trigger != "delayed":
        raise ValueError(f"unknown trigger {trigger!r}")
    a_b, a_e, a_0 = btilde_coefficients(k, T_M)
    g = expA_inf(k, T_M) if growth is None else growth
    return PostCondition(
        g * math.exp(k.beta * T_M / 2.0),
        -c3 * a_b,
        -c3 * a_e,
        c3 * (1.0 - a_0) + 1.0 - alpha(k, T_M),
    )


def pk_lower(cond: PostCondition, b: float, eps_minus: float, guard: float = 0.0) -> int | None:
    """p̲_k of (20), (24) or (29): the least integer p with
    ``weight (1 + guard) ε(t_k^-) / 2^p ≤ room(b, ε(t_k^-))``, decided exactly
    (:func:`smallest_power_of_two`); ``None`` where room ≤ 0 (no number of bits would do).

    May be ≤ 0 (then one bit per coordinate, the least a packet carries, is more than
    enough).
    """
    room = cond.room(b, eps_minus)
    if not room > 0.0:
        return None
    return smallest_power_of_two(cond.weight * (1.0 + guard) * eps_minus, room)
