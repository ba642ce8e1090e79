"""The design record: every constant of the paper, every assumption's outcome, frozen.

A :class:`Design` is built by :mod:`bitrate_etc.build` (:func:`~bitrate_etc.build.build_design`
from matrices, :func:`~bitrate_etc.build.design_from_experiment` from an experiment file),
which validates, computes and checks; this module only holds the record and what follows
from its fields (V, V_d, ε, the rates of Proposition III.2 and Corollaries IV.4, V.6, V.7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from . import bounds as bd
from . import rates
from ._linalg import FloatArray, inf_norm, two_norm
from .channel import (
    Channel,
)
from .checks import Check, json_float
from .coding.base import CodingScheme
from .plant import Plant

if TYPE_CHECKING:
    from .experiment import Experiment

__all__ = ["Check", "Design", "TMRule", "TriggerKind"]

TriggerKind = Literal["finite", "bounded", "delayed", "threshold"]
#: ``channel.T_M`` rules: ``"paper"`` is Section VI's 0.8 min{Γ1(1,1), T, T*};
#: ``"auto"`` is that value when it meets every condition on T_M, else 0.8 times the
#: largest T_M that meets them (see :func:`~bitrate_etc.build.choose_T_M`)
TMRule = Literal["auto", "paper"]


@dataclass(frozen=True, eq=False)
class Design:
    """A checked design: the constants of Sections III to V for one plant and scenario.

    Attributes follow the paper's symbols (see the docstrings of :mod:`bitrate_etc.bounds`).
    ``x0``, ``xhat0``, ``de0`` and ``Vd0`` are the initial data of the zoom-in stage. The
    constants of Lemma IV.1 live in :attr:`constants` (those of the coding scheme: the
    modal scheme's use its modal rate μ̄ and ν_m); the attributes ``W``, ``w``, ``theta``,
    ``c``, ``c1``, ``c2``, ``V0``, ``T``, ``pbar``, ``gamma1`` and ``T_star`` derive from
    them, so nothing can disagree. ``nu`` is the plant's disturbance bound ν of (3).
    """

    title: str
    plant: Plant
    K: FloatArray
    Q: FloatArray
    P: FloatArray
    trigger: TriggerKind
    a: float
    sigma: float
    nu: float
    T_M: float
    channel: Channel
    x0: FloatArray
    xhat0: FloatArray
    de0: float
    Vd0: float
    t0: float
    checks: tuple[Check, ...]
    constants: bd.LemmaConstants = field(repr=False)
    #: the coding scheme (:mod:`bitrate_etc.schemes`): the paper's hypercube quantizer
    #: (13) unless the design was adapted to another
    coding: CodingScheme = field(repr=False)
    #: how T_M was chosen: ``"given"`` (a number in the file), ``"paper"`` or ``"auto: ..."``
    #: with the reason (see :func:`~bitrate_etc.build.choose_T_M`); ``"none"`` for
    #: instantaneous triggers
    T_M_rule: str = "none"
    #: the experiment the design was built from
    #: (:func:`~bitrate_etc.build.design_from_experiment`; ``None`` from
    #: :func:`~bitrate_etc.build.build_design`): :func:`bitrate_etc.simulate` runs a design
    #: that has one with
    #: its ``[simulation]`` and ``[disturbance]`` tables, so that the design and the
    #: experiment give the same run
    experiment: Experiment | None = field(default=None, repr=False)

    # ------------------------------------------------------------------ the constants
    @property
    def Abar(self) -> FloatArray:
        """Ā = A + BK."""
        return self.plant.A + self.plant.B @ self.K

    @property
    def beta(self) -> float:
        return self.constants.beta

    @property
    def W(self) -> float:
        return self.constants.W

    @property
    def w(self) -> float:
        return self.constants.w

    @property
    def theta(self) -> float:
        return self.constants.theta

    @property
    def c(self) -> float:
        return self.constants.c

    @property
    def c1(self) -> float:
        return self.constants.c1

    @property
    def c2(self) -> float:
        return self.constants.c2

    @property
    def V0(self) -> float:
        return self.constants.V0

    @property
    def T(self) -> float:
        return self.constants.T

    @property
    def pbar(self) -> int:
        return self.constants.pbar

    @cached_property
    def gamma1(self) -> float:
        """Γ1(1, 1) of (17) (computed once per record, as the scalars below)."""
        return bd.gamma1(self.constants, 1.0, 1.0)

    @cached_property
    def T_star(self) -> float:
        """T* = min{τ ≥ 0 : φ(τ, 1/2^p̄) = 1} (Section V, before Assumption (A))."""
        return bd.T_star(self.constants)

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

    @cached_property
    def normA(self) -> float:
        """‖A‖₂ of the plant (the modal scheme's constants use its modal rate μ̄ in its
        place: :attr:`mu_bar`)."""
        return two_norm(self.A)

    @property
    def mu_bar(self) -> float | None:
        """The modal rate μ̄ that the modal scheme's Lemma IV.1 constants use in place of
        ‖A‖₂ (docs/theory/modal-quantizer.md); ``None`` for the paper's hypercube."""
        return getattr(self.coding, "mu_bar", None)

    @cached_property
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
        k = self.constants
        return (self.Vd0 - k.V0) * math.exp(-k.beta * (t - self.t0)) + k.V0

    def eps(self, de: float, t: float) -> float:
        """ε(t) = d_e(t) / (c √V_d(t)), eq. (16)."""
        return de / (self.c * math.sqrt(self.Vd(t)))

    @property
    def b0(self) -> float:
        """b(t0) = V(x(t0)) / V_d(t0), eq. (14)."""
        return self.V(self.x0) / self.Vd0

    @property
    def eps0(self) -> float:
        """ε(t0) = N(t0) / (c √V_d(t0)), N the scheme's ε-numerator of the initial box
        (the hypercube's: d_e(t0))."""
        return self.eps(self.coding.numerator(self.coding.initial(self.de0)), self.t0)

    @property
    def quantizer(self) -> str:
        """The coding scheme's registered name (``"hypercube"``: the paper's)."""
        return str(self.coding.name)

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
            "gamma1": json_float(self.gamma1),
            "T": self.T,
            "T_star": json_float(self.T_star),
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
            "h_ch0": json_float(bd.h_ch(self.constants, self.eps0, self.b0)),
            "quantizer": self.quantizer,
            "norm_A_2": self.normA,
            "norm_A_inf": self.normA_inf,
            "modal_rate_mu_bar": self.mu_bar,
            "necessary_rate_bps": self.necessary_rate_bps,
            "sufficient_rate_bps": self.sufficient_rate_bps,
            "assumptions": [c.to_dict() for c in self.checks],
        }
