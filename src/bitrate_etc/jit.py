"""The certified detector's inner loops compiled with numba, with the reference's
arithmetic in its order, without Python's per-operation cost.

:mod:`bitrate_etc.events` and :mod:`bitrate_etc.flow` are the reference; four kernels
(:mod:`bitrate_etc._jit_kernels`) do what they do for the hypercube's batched path:

* the refinement's iterations (:func:`refine`, of :func:`bitrate_etc.events._refine`)
  while they take the common path: a step proposed by the quadratic model, its point of
  the exact flow (the Taylor polynomial of :meth:`~bitrate_etc.flow.LinearFlow.step`), and
  either the values there fire or the first bound of :func:`~bitrate_etc.events._certify`
  accepts the step. Any other iteration (a step that bound refuses, whose other bounds
  are the reference's to try; a step beyond the Taylor polynomial's reach; a ν-term near
  the log domain of :func:`~bitrate_etc.bounds.nu_term`) is handed to the reference
  (:func:`~bitrate_etc.events._newton_iteration`) with the state the compiled loop
  reached, and the compiled loop resumes after it: the iterations are those the
  reference would have taken alone;
* the batched certificate's bounds (:func:`batch_bounds`, of
  :func:`bitrate_etc.events._batch_bounds`), but for their retry with the block-by-block
  bound of the fourth derivative of V (:class:`~bitrate_etc.flow.BlockBound`), which
  stays the reference's;
* a batch's rows after its times (:meth:`FlowData.batch_rows`, of
  :meth:`LinearFlow.batch <bitrate_etc.flow.LinearFlow.batch>`; for n < 8), whose times,
  V_d and ν-term stay numpy's (numpy's own exp is not libm's);
* a point of the flow (:meth:`FlowData.point`, of
  :meth:`LinearFlow.point <bitrate_etc.flow.LinearFlow.point>`).

(The modal scheme's greedy allocation has its own kernel in the coding layer,
:mod:`bitrate_etc.coding._modal_kernels`: scalar code, no BLAS.)

Every operation is the reference's, in its order (IEEE binary64 without fast-math,
Python's ``max``/``min`` and numpy's ``maximum``/``minimum`` on NaN, the same BLAS
products on arrays of the same layout), so a run is the same bit for bit with or without
them: ``tests/unit/test_jit.py`` compares the two on every example and on random plants,
and each kernel's output with the reference's at every call of a few runs.

They are used where numba imports, the environment variable ``BITRATE_ETC_JIT`` is not
``0``, they run now (:func:`bitrate_etc._numba.ready`) and numba's BLAS products are
numpy's bit for bit (:func:`blas_agrees`: numba calls scipy's BLAS, numpy its own),
decided when a flow first certifies a batch (:func:`data`; n ≤ 8). numba caches the
compiled code on disk (``cache=True``, beside the module or in numba's cache folder).
Their compilation takes 8 to 11 s: after an installation a background process does it
(:mod:`bitrate_etc.warm_kernels`) while the runs take the reference, unless
``BITRATE_ETC_JIT=1`` (compiled at their first use, in the process); a process then loads
them in about 0.2 s.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from . import _jit_layout as L
from ._linalg import ROWS_IN_PYTHON, FloatArray
from ._numba import available, ready
from .flow import Point

if TYPE_CHECKING:
    from .flow import Batch, LinearFlow

__all__ = ["FlowData", "Refined", "batch_bounds", "data", "enabled", "refine"]

UNUSED = L.UNUSED
#: the ν-term of a flow without one (the kernels take an empty array)
_NO_GROWTH = np.zeros(0)


def enabled() -> bool:
    """The compiled kernels are used: ``BITRATE_ETC_JIT`` is not ``0``, numba imports
    (:func:`bitrate_etc._numba.available`), they run now (:func:`bitrate_etc._numba.ready`:
    numba's disk cache holds them, or ``BITRATE_ETC_JIT=1``), and numba's BLAS products
    are numpy's bit for bit (:func:`blas_agrees`)."""
    if not available():
        return False
    from . import _jit_kernels

    return ready(_jit_kernels) and blas_agrees()


@functools.lru_cache(maxsize=1)
def blas_agrees() -> bool:
    """numba's matrix products (through scipy's BLAS) equal numpy's (its own BLAS) bit for
    bit on the shapes and layouts the kernels use: stacked powers times a state and times
    Φ, z ⊗ z against the forms in their transposed layout. Two BLAS builds (an MKL numpy
    beside an OpenBLAS scipy, say) may sum in other orders, and the kernels would then no
    longer be the reference's arithmetic: they are not used there. Decided once per process
    (the libraries loaded do not change while it runs; the one entry of this cache)."""
    from . import _jit_kernels as K

    rng = np.random.default_rng(20261224)
    for N, n in ((4, 2), (6, 3), (8, 4), (14, 7)):
        for rows in (1, 7, 33):
            pairs = (
                (rng.normal(size=(rows * N, N)), rng.normal(size=N)),  # powers times z
                (rng.normal(size=(rows * n, n)), rng.normal(size=(n, n))),  # times Φ
                (rng.normal(size=(rows, N * N)), rng.normal(size=(7, N * N)).T),  # the forms
                (rng.normal(size=rows), rng.normal(size=(rows, N * N))),  # Taylor terms
                (rng.normal(size=N * N), rng.normal(size=N * N)),  # |z ⊗ z| against |P|
            )
            for A, B in pairs:
                if not np.array_equal(K.product(A, B), A @ B):
                    return False
    return True


@dataclass(frozen=True, eq=False)
class FlowData:
    """What the compiled kernels need of one :class:`~bitrate_etc.flow.LinearFlow`,
    packed once per flow: its arrays, and its scalars in ``cst`` (the positions ``C_*``
    of :mod:`bitrate_etc._jit_layout`); and its point, compiled (:meth:`point`)."""

    cst: FloatArray
    Mpow: FloatArray
    Q5: FloatArray
    absG0: FloatArray
    A: FloatArray
    wH4: FloatArray
    wmu: FloatArray
    G_err: FloatArray
    reach: FloatArray
    #: the kernels' module (:mod:`bitrate_etc._jit_kernels`), imported with the data
    kernels: Any

    def batch_rows(
        self,
        P: FloatArray,
        PA: FloatArray,
        tail: tuple[FloatArray, FloatArray],
        a: Point,
        delta: float,
        grow: FloatArray | None,
    ) -> tuple[FloatArray, ...]:
        """The rows of :meth:`LinearFlow.batch <bitrate_etc.flow.LinearFlow.batch>` after
        its times, compiled (:func:`bitrate_etc._jit_kernels.batch_rows`): (Z, Φ, the
        forms a row per point, ‖Φ‖∞, d_e, V's rounding bound, the weights' ‖W z‖²)."""
        st = np.empty(L.P_FIELDS)
        _pack_point(st, a)
        out: tuple[FloatArray, ...] = self.kernels.batch_rows(
            P, PA, tail[0], tail[1], np.ascontiguousarray(a.z), np.ascontiguousarray(a.Phi),
            st, np.array(a.w2, dtype=float), _NO_GROWTH if grow is None else grow, delta,
            self.Q5, self.absG0, self.G_err, float(self.cst[L.C_VR_FACTOR]),
        )  # fmt: skip
        return out

    def point(
        self, t: float, z: FloatArray, Phi: FloatArray, delta: float, t_ref: float
    ) -> Point | None:
        """:meth:`LinearFlow.point <bitrate_etc.flow.LinearFlow.point>` compiled (the
        hypercube's), the same fields bit for bit; ``None`` where the ν-term is near its
        log domain (:func:`~bitrate_etc.bounds.nu_term`), which is the reference's."""
        K = self.kernels
        cst = self.cst
        if cst[L.C_NU] != 0.0 and cst[L.C_NORMA] * (t - t_ref) > L.NU_LOG_DOMAIN:
            return None
        out = np.empty(L.P_FIELDS)
        w2 = np.empty(self.wH4.shape[0])
        K.point_into(
            t, np.ascontiguousarray(z), np.ascontiguousarray(Phi), delta, t_ref, cst, self.Q5,
            self.absG0, self.G_err, out, w2,
        )  # fmt: skip
        return _unpack_point(out.tolist(), z, Phi, w2)


def _pack_point(st: FloatArray, p: Point) -> None:
    """p's fields into the head of the kernels' state layout (S_T .. S_VR)."""
    st[L.S_T], st[L.S_V], st[L.S_DV], st[L.S_D2V], st[L.S_D3V] = p.t, p.V, p.dV, p.d2V, p.d3V
    st[L.S_Z2], st[L.S_PHI_INF], st[L.S_VD], st[L.S_DE] = p.z2, p.Phi_inf, p.Vd, p.de
    st[L.S_IMAX], st[L.S_VR] = p.imax, p.Vr


def _unpack_point(v: list[float], z: FloatArray, Phi: FloatArray, w2: FloatArray) -> Point:
    """The point whose fields a kernel wrote in the head of the state layout ``v``."""
    return Point(
        t=v[L.S_T], z=z, Phi=Phi, V=v[L.S_V], dV=v[L.S_DV], d2V=v[L.S_D2V], d3V=v[L.S_D3V],
        z2=v[L.S_Z2], Phi_inf=v[L.S_PHI_INF], Vd=v[L.S_VD], de=v[L.S_DE],
        imax=int(v[L.S_IMAX]), Vr=v[L.S_VR], w2=tuple(w2.tolist()),
    )  # fmt: skip


#: why the compiled loop handed a refinement back (:data:`Refined.handed`), by the
#: kernel's HAND_* codes
HANDED = (None, "nan", "nu-term", "expm", "refused")


@dataclass(slots=True)
class Refined:
    """The state of a refinement after the compiled iterations (:func:`refine`).

    Attributes
    ----------
    found : bool
        The event is at ``p`` (a step of at most the tolerance from p fired, or the
        crossing is known to be within it), for the conditions ``hits``.
    p, t_hi, hits, steps, boost, cap :
        Otherwise the state of :func:`~bitrate_etc.events._refine` at the start of
        ``iteration``, the first the reference must take (``newton_max``: none is left).
    handed : str or None
        Why the compiled loop stopped short: ``"refused"`` (a step the certificate's
        first bound refuses), ``"expm"`` (a step beyond the Taylor polynomial),
        ``"nu-term"`` (near the log domain of the ν-term), ``"nan"``; ``None``: it did not.
    """

    found: bool
    p: Point
    t_hi: float
    hits: list[int]
    steps: int
    boost: float
    cap: float
    iteration: int
    handed: str | None


def data(flow: LinearFlow) -> FlowData | None:
    """The packed data of ``flow`` (made at the first call, kept by the flow), or ``None``
    where the compiled kernels are not used: not :func:`enabled`, not the hypercube's
    batched path (``flow.batched``), n above
    :data:`~bitrate_etc._linalg.ROWS_IN_PYTHON` (where
    :func:`~bitrate_etc._linalg.inf_norm_row` sums with numpy, in numpy's order) or no
    Taylor polynomial (M^k overflows)."""
    fd = flow.compiled
    if fd is None:
        fd = UNUSED
        if flow.batched and flow.n <= ROWS_IN_PYTHON and enabled():
            inputs = flow.kernel_inputs()
            if inputs["taylor_ok"]:
                fd = _pack(flow, inputs)
        flow.compiled = fd
    return None if fd is UNUSED else fd


def _pack(flow: LinearFlow, f: dict[str, Any]) -> FlowData:
    d = flow.design
    k = d.constants
    cst = np.empty(L.CST)
    cst[L.C_BETA], cst[L.C_V0], cst[L.C_VD0], cst[L.C_T0] = k.beta, k.V0, d.Vd0, d.t0
    cst[L.C_NU], cst[L.C_NORMA], cst[L.C_NORMA_INF] = f["nu"], f["normA"], f["normA_inf"]
    cst[L.C_NORMA2_INF], cst[L.C_NORMM_INF] = f["normA2_inf"], f["normM_inf"]
    cst[L.C_NORM_H4], cst[L.C_MU], cst[L.C_VR_FACTOR] = f["norm_H4"], f["mu"], f["Vr_factor"]
    cst[L.C_REACH_MAX] = f["reach_max"]
    from . import _jit_kernels

    names = ("Mpow", "Q5", "absG0", "A", "wH4", "wmu", "G_err", "reach")
    return FlowData(cst=cst, kernels=_jit_kernels, **{name: f[name] for name in names})


def refine(
    fd: FlowData,
    co_rows: FloatArray,
    p: Point,
    t_hi: float,
    hits: list[int],
    steps: int,
    boost: float,
    cap: float,
    iteration: int,
    delta: float,
    t_ref: float,
    rtol: float,
    newton_max: int,
    safety: float,
) -> Refined:
    """The iterations of :func:`~bitrate_etc.events._refine` from its state at the start
    of iteration ``iteration`` (``p``, ``t_hi``, ``hits``, ``steps``, ``boost``, ``cap``:
    ``events._Newton``) while they take the common path, up to ``newton_max``; the
    conditions' coefficients ``co_rows`` (``events._Coef.rows``); ``safety``: the
    certificate's relative margin (``events._SAFETY``).

    See :class:`Refined`."""
    K = fd.kernels
    n = p.Phi.shape[0]
    st = np.empty(L.STATE)
    _pack_point(st, p)
    st[L.S_T_HI], st[L.S_STEPS], st[L.S_BOOST], st[L.S_CAP] = t_hi, steps, boost, cap
    st[L.S_IT] = iteration
    nc = co_rows.shape[1]
    hit = np.zeros(nc, dtype=np.bool_)
    hit[hits] = True
    found, why, moved, z, Phi, w2 = K.refine_loop(
        st, np.ascontiguousarray(p.z), np.ascontiguousarray(p.Phi),
        np.array(p.w2, dtype=float), hit, co_rows, delta, t_ref, rtol, newton_max, safety,
        fd.cst, fd.Mpow, fd.Q5, fd.absG0, fd.A, fd.wH4, fd.wmu, fd.G_err, fd.reach,
    )  # fmt: skip
    if moved:
        p = _unpack_point(st.tolist(), z, Phi.reshape(n, n), w2)
    return Refined(
        found=bool(found),
        p=p,
        t_hi=float(st[L.S_T_HI]),
        hits=[i for i in range(nc) if hit[i]],
        steps=int(st[L.S_STEPS]),
        boost=float(st[L.S_BOOST]),
        cap=float(st[L.S_CAP]),
        iteration=int(st[L.S_IT]),
        handed=HANDED[why],
    )


def batch_bounds(
    fd: FlowData, co_rows: FloatArray, B: Batch, delta: float, V0: float, safety: float
) -> tuple[FloatArray, FloatArray]:
    """:func:`~bitrate_etc.events._batch_bounds` of a batch without the block bound,
    compiled (:func:`bitrate_etc._jit_kernels.batch_bounds`): (max g per point, each
    condition's bound plus margin per step), the reference's values."""
    K = fd.kernels
    hc = B.hc
    grow = _NO_GROWTH if B.grow is None else B.grow
    out: tuple[FloatArray, FloatArray] = K.batch_bounds(
        B.V, B.dV, B.d2V, B.d3V, B.z2, B.w2, B.Vd, B.de, B.Phi_inf, grow, B.Vr,
        hc.per_step, hc.k4w_rows, hc.interp, co_rows, delta, V0, safety,
    )  # fmt: skip
    return out
