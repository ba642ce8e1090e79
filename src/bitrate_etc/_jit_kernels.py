"""numba kernels of :mod:`bitrate_etc.jit` (imported at their first use only: this
module imports numba). Each function mirrors one function of the reference, named in its
docstring, operation for operation: Python's ``max(a, b)`` is ``b if b > a else a`` here
(:func:`pmax`), its ``min`` likewise, so that NaN goes where the reference sends it."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._jit_layout import (
    C_BETA,
    C_MU,
    C_NORM_H4,
    C_NORMA,
    C_NORMA2_INF,
    C_NORMA_INF,
    C_NORMM_INF,
    C_NU,
    C_REACH_MAX,
    C_T0,
    C_V0,
    C_VD0,
    C_VR_FACTOR,
    CO_ABS_KAPPA,
    CO_ALPHA,
    CO_CG,
    CO_KAPPA,
    CO_KAPPA_B,
    CO_KAPPA_B2,
    F_EXP_HALF,
    F_H,
    F_H2_8,
    F_HALF,
    F_K4,
    F_Q_RATIO,
    HAND_EXPM,
    HAND_NAN,
    HAND_NONE,
    HAND_NU,
    HAND_REFUSED,
    NU_LOG_DOMAIN,
    P_FIELDS,
    S_BOOST,
    S_CAP,
    S_D2V,
    S_D3V,
    S_DE,
    S_DV,
    S_IMAX,
    S_IT,
    S_PHI_INF,
    S_STEPS,
    S_T,
    S_T_HI,
    S_V,
    S_VD,
    S_VR,
    S_Z2,
)
from ._jit_ops import npmax, npmin, pmax, pmin


@njit(cache=True, inline="always")
def _exp(x: float) -> float:
    """flow._exp."""
    return math.exp(x) if x < 709.0 else math.inf


@njit(cache=True)
def _inf_norm_row(M: np.ndarray) -> tuple[float, int]:
    """_linalg.inf_norm_row for matrices of at most 8 rows and columns."""
    rows = M.shape[0]
    sums = np.empty(rows)
    total = 0.0
    for i in range(rows):
        s = 0.0
        for j in range(M.shape[1]):
            s += abs(M[i, j])
        sums[i] = s
        total += s
    if total != total:
        return math.nan, -1
    top = sums[0]
    for i in range(1, rows):
        top = pmax(top, sums[i])
    for i in range(rows):
        if sums[i] == top:
            return top, i
    return top, -1


@njit(cache=True)
def _nu_term(nu: float, rate: float, tau: float) -> float:
    """bounds.nu_term below its log-domain threshold (the caller hands back beyond)."""
    if nu == 0.0:
        return 0.0
    x = rate * tau
    if abs(x) < 1e-300:
        return nu * tau
    return nu * (math.expm1(x) / rate)


@njit(cache=True)
def point_into(
    t: float, z: np.ndarray, Phi: np.ndarray, delta: float, t_ref: float,
    cst: np.ndarray, Q5: np.ndarray, absG0: np.ndarray, G_err: np.ndarray,
    out: np.ndarray, w2: np.ndarray,
) -> None:  # fmt: skip
    """flow.LinearFlow.point of the hypercube scheme: ``out`` gets (t, V, dV, d2V, d3V,
    z2, Phi_inf, Vd, de, imax, Vr), ``w2`` the weights' ‖W z‖² bounds."""
    N = z.shape[0]
    zz = np.empty(N * N)
    for i in range(N):
        for j in range(N):
            zz[i * N + j] = z[i] * z[j]
    vals = zz @ Q5
    z2 = vals[4]
    for i in range(w2.shape[0]):
        w2[i] = vals[5 + i] + G_err[i] * z2
    Phi_inf, imax = _inf_norm_row(Phi)
    de = Phi_inf * delta + _nu_term(cst[C_NU], cst[C_NORMA], t - t_ref)
    Vd = (cst[C_VD0] - cst[C_V0]) * math.exp(-cst[C_BETA] * (t - cst[C_T0])) + cst[C_V0]
    Vr = np.abs(zz) @ absG0 * cst[C_VR_FACTOR]
    out[S_T], out[S_V], out[S_DV], out[S_D2V] = t, vals[0], vals[1], vals[2]
    out[S_D3V] = vals[3]
    out[S_Z2], out[S_PHI_INF], out[S_VD], out[S_DE] = z2, Phi_inf, Vd, de
    out[S_IMAX], out[S_VR] = imax, Vr


@njit(cache=True, inline="always")
def _margin(scale: float, alpha: float, Vr: float, safety: float) -> float:
    """events._margin."""
    return pmax(safety * scale, 2.0 * abs(alpha) * Vr)


@njit(cache=True)
def _smooth_sup(
    alpha: float, kappa: float, a: np.ndarray, b: np.ndarray, h: float, la: float,
    lb: float, supV2: float, beta: float, V0: float,
) -> float:  # fmt: skip
    """flow.LinearFlow.smooth_sup with an affine ℓ and ``supV2`` given."""
    L = alpha * supV2 + abs(kappa) * beta * beta * (a[S_VD] - V0)
    sa = alpha * a[S_V] + kappa * a[S_VD]
    sb = alpha * b[S_V] + kappa * b[S_VD]
    dsa = alpha * a[S_DV] - kappa * beta * (a[S_VD] - V0)
    dsb = alpha * b[S_DV] - kappa * beta * (b[S_VD] - V0)
    if la != 0.0 or lb != 0.0:  # Python's truth of floats (NaN is true)
        dl = (lb - la) / h
        sa, sb, dsa, dsb = sa + la, sb + lb, dsa + dl, dsb + dl
    q = L * h * h / 8.0
    out = pmax(sa, sa + 0.5 * dsa * h + q)
    out = pmax(out, sb)
    return pmax(out, sb - 0.5 * dsb * h + q)


@njit(cache=True)
def _certified(
    a: np.ndarray, b: np.ndarray, wa: np.ndarray, h: float, delta: float, co: np.ndarray,
    cst: np.ndarray, wH4: np.ndarray, wmu: np.ndarray, safety: float,
) -> bool:  # fmt: skip
    """events._certify's first bound (flow.phi_falling or flow.phi_sup, flow.sup_V2
    without the block bound, events._holds per condition): True where every condition
    holds; False where one is refused (the reference then tries its other bounds)."""
    beta, V0 = cst[C_BETA], cst[C_V0]
    nA, nA2 = cst[C_NORMA_INF], cst[C_NORMA2_INF]
    Pa, Pb = a[S_PHI_INF], b[S_PHI_INF]
    grow = b[S_DE] - b[S_PHI_INF] * delta
    # LinearFlow.phi_falling
    falling = False
    Ea = Eb = 0.0
    if Pb < Pa:
        q = nA2 * h * h / 8.0
        if q < 0.5:
            R = q * (Pa + Pb) / (1.0 - q)
            if Pa + R <= math.sqrt(Pa * Pb) * _exp(0.5 * nA * h):
                falling = True
                Ea, Eb = Pa + R, Pb + R
    if falling:
        Da, Db = Ea * delta + grow, Eb * delta + grow
    else:  # LinearFlow.phi_sup
        old = math.sqrt(Pa * Pb) * _exp(0.5 * nA * h)
        q = nA2 * h * h / 8.0
        sup = pmin(old, pmax(Pa, Pb) + q * (Pa + Pb) / (1.0 - q)) if q < 0.5 else old
        Da = Db = sup * delta + grow
    ra, rb = math.sqrt(a[S_VD]), math.sqrt(b[S_VD])
    # LinearFlow.sup_V2 without blocks
    sup4 = cst[C_NORM_H4] * _exp(2.0 * pmax(cst[C_MU], 0.0) * h) * a[S_Z2]
    for i in range(wH4.shape[0]):
        sup4 = pmin(sup4, wH4[i] * _exp(2.0 * pmax(wmu[i], 0.0) * h) * wa[i])
    K4h = sup4 * h * h / 8.0
    base = pmax(abs(a[S_D2V]) + 0.5 * abs(a[S_D3V]) * h, abs(b[S_D2V]) + 0.5 * abs(b[S_D3V]) * h)
    supV2 = base + K4h
    Vr = pmax(a[S_VR], b[S_VR])
    for i in range(co.shape[1]):
        alpha, kappa, cg = co[CO_ALPHA, i], co[CO_KAPPA, i], co[CO_CG, i]
        la, lb = cg * Da * ra, cg * Db * rb
        s_up = _smooth_sup(alpha, kappa, a, b, h, la, lb, supV2, beta, V0)
        scale = abs(alpha * a[S_V]) + abs(kappa * a[S_VD]) + la
        if not s_up + _margin(scale, alpha, Vr, safety) < 0.0:
            return False
    return True


@njit(cache=True)
def refine_loop(
    st: np.ndarray, z: np.ndarray, Phi: np.ndarray, w2: np.ndarray, hit: np.ndarray,
    co: np.ndarray, delta: float, t_ref: float, rtol: float, newton_max: int, safety: float,
    cst: np.ndarray, Mpow: np.ndarray, Q5: np.ndarray, absG0: np.ndarray, A: np.ndarray,
    wH4: np.ndarray, wmu: np.ndarray, G_err: np.ndarray, reach: np.ndarray,
) -> tuple[bool, int, bool, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """events._refine's iterations (with events._slopes, events._values, flow.step,
    flow.advance, flow.point) while they take the common path; see jit.refine.

    Returns (found, why, moved, z, Φ, w2) with the point's scalars and the loop's state in
    ``st`` and the conditions that fired in ``hit``; ``moved``: p is not the start."""
    N = z.shape[0]
    n = Phi.shape[0]
    nc = co.shape[1]
    beta, V0 = cst[C_BETA], cst[C_V0]
    nu, normA = cst[C_NU], cst[C_NORMA]
    p = st[:P_FIELDS].copy()
    q = np.empty(P_FIELDS)
    wq = np.empty_like(w2)
    g1s = np.empty(nc)
    Ks = np.empty(nc)
    vq = np.empty(nc)
    moved = False
    t_hi, steps, boost, cap = st[S_T_HI], st[S_STEPS], st[S_BOOST], st[S_CAP]
    it = int(st[S_IT])
    found = False
    why = HAND_NONE
    while it < newton_max:
        t = p[S_T]
        tol = rtol * pmax(1.0, abs(t))
        hi = t_hi - t
        if hi <= tol:
            found = True
            break
        root = math.sqrt(p[S_VD])
        # events._slopes
        r = int(p[S_IMAX])
        if r < 0:
            r = _inf_norm_row(Phi)[1]
            if r < 0:
                why = HAND_NAN
                break
        ArPhi = A[r] @ Phi
        dPhi = 0.0
        for j in range(n):
            dPhi += math.copysign(1.0, Phi[r, j]) * ArPhi[j]
        if nu != 0.0:
            xg = normA * (t - t_ref)
            if xg > NU_LOG_DOMAIN:
                why = HAND_NU
                break
            dgrow = nu * math.exp(xg)
        else:
            dgrow = 0.0
        dde = dPhi * delta + dgrow
        dVd = -beta * (p[S_VD] - V0)
        d2Vd = beta * beta * (p[S_VD] - V0)
        for i in range(nc):
            alpha, kappa, cg = co[CO_ALPHA, i], co[CO_KAPPA, i], co[CO_CG, i]
            g1s[i] = (
                alpha * p[S_DV] + kappa * dVd + cg * (dde * root + p[S_DE] * dVd / (2.0 * root))
            )
            L = alpha * abs(p[S_D2V]) + abs(kappa) * d2Vd
            s2 = abs(alpha * p[S_D2V] + kappa * d2Vd)
            e2 = cg * root * delta * p[S_PHI_INF] * cst[C_NORMA2_INF]
            Ks[i] = 0.5 * s2 + 0.25 * L + 0.75 * e2 + 1e-300
        # the step the model proposes (events._refine)
        sigma = math.inf
        for i in range(nc):
            alpha, kappa, cg = co[CO_ALPHA, i], co[CO_KAPPA, i], co[CO_CG, i]
            de_term = cg * p[S_DE] * root
            g = alpha * p[S_V] + kappa * p[S_VD] + de_term
            m4 = 4.0 * _margin(
                abs(alpha * p[S_V]) + abs(kappa * p[S_VD]) + de_term, alpha, p[S_VR],
                safety,
            )  # fmt: skip
            near = g + m4 >= 0.0
            if not near:
                g += m4
            elif g >= 0.0:
                sigma = 0.0
                break
            K = Ks[i] * boost
            g1 = g1s[i]
            den = g1 + math.sqrt(g1 * g1 - 4.0 * K * g)
            root_k = -2.0 * g / den if den > 0.0 else math.inf
            sigma = pmin(sigma, 0.5 * root_k if near else root_k)
        if not sigma < hi:
            sigma = 0.5 * hi
        sigma = pmax(pmin(sigma, cap), tol)
        # flow.step: the Taylor polynomial (beyond its reach the reference's expm)
        x = cst[C_NORMM_INF] * abs(sigma)
        if x > cst[C_REACH_MAX]:
            why = HAND_EXPM
            break
        m = 1
        while reach[m] < x:
            m += 1
        coef = np.empty(m + 1)
        coef[0] = 1.0
        cc = 1.0
        for k in range(1, m + 1):
            cc = cc * sigma / k
            coef[k] = cc
        E = (coef @ Mpow[: m + 1]).reshape(N, N)
        # flow.advance
        zq = E @ z
        Phiq = np.ascontiguousarray(E[n : 2 * n, n : 2 * n]) @ Phi
        tq = t + sigma
        if nu != 0.0 and normA * (tq - t_ref) > NU_LOG_DOMAIN:
            why = HAND_NU
            break
        point_into(tq, zq, Phiq, delta, t_ref, cst, Q5, absG0, G_err, q, wq)
        # events._values
        vmax = 0.0
        root_q = math.sqrt(q[S_VD])
        for i in range(nc):
            alpha, kappa, cg = co[CO_ALPHA, i], co[CO_KAPPA, i], co[CO_CG, i]
            vq[i] = alpha * q[S_V] + kappa * q[S_VD] + cg * q[S_DE] * root_q
            vmax = vq[i] if i == 0 else pmax(vmax, vq[i])
        if vmax >= 0.0:
            steps += 1
            t_hi = tq
            for i in range(nc):
                hit[i] = vq[i] >= 0.0
            if sigma <= tol:
                found = True
                it += 1
                break
            boost *= 4.0
            cap = 0.5 * sigma
            it += 1
            continue
        if not _certified(p, q, w2, sigma, delta, co, cst, wH4, wmu, safety):
            why = HAND_REFUSED
            break
        steps += 1
        p[:] = q
        z, Phi = zq, Phiq
        w2 = wq.copy()
        moved = True
        cap = math.inf
        it += 1
    st[:P_FIELDS] = p
    st[S_T_HI], st[S_STEPS], st[S_BOOST], st[S_CAP] = t_hi, steps, boost, cap
    st[S_IT] = it
    return found, why, moved, z, Phi, w2


@njit(cache=True)
def batch_bounds(
    V: np.ndarray, dV: np.ndarray, d2V: np.ndarray, d3V: np.ndarray, z2: np.ndarray,
    w2: np.ndarray, Vd: np.ndarray, de: np.ndarray, Phi_inf: np.ndarray, grow: np.ndarray,
    Vr: np.ndarray, fac: np.ndarray, k4w: np.ndarray, interp: bool, co: np.ndarray,
    delta: float, V0: float, safety: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """events._batch_bounds without the block bound, element by element in numpy's
    order: the batch's points (V .. Vr; ``grow`` empty where ν = 0), the steps' factors
    ``fac`` (rows F_*: StepFactors.per_step) and ``k4w`` (a row per weight), the
    conditions' coefficients ``co`` (rows CO_*: events._Coef.rows). Returns (gmax, ub)
    as the reference does."""
    m = V.shape[0] - 1  # steps
    nc = co.shape[1]
    nw = w2.shape[0]
    gmax = np.empty(m + 1)
    root = np.empty(m + 1)
    s = np.empty((nc, m + 1))
    for j in range(m + 1):
        root[j] = math.sqrt(Vd[j])
        for i in range(nc):
            s[i, j] = co[CO_ALPHA, i] * V[j] + co[CO_KAPPA, i] * Vd[j]
            g = s[i, j] + co[CO_CG, i] * (de[j] * root[j])
            gmax[j] = g if i == 0 else npmax(gmax[j], g)
    ub = np.empty((nc, m))
    for j in range(m):
        Pa, Pb = Phi_inf[j], Phi_inf[j + 1]
        Dphi = math.sqrt(Pa * Pb) * fac[F_EXP_HALF, j]
        Ea = Eb = Dphi
        if interp:
            R = fac[F_Q_RATIO, j] * (Pa + Pb)
            falling = (Pb < Pa) and (Pa + R <= Dphi)
            Dphi = npmin(Dphi, npmax(Pa, Pb) + R)
            Ea = Eb = Dphi
            if falling:
                Ea, Eb = Pa + R, Pb + R
        Da, Db = Ea * delta, Eb * delta
        if grow.shape[0] > 0:
            Da, Db = Da + grow[j + 1], Db + grow[j + 1]
        K4h = fac[F_K4, j] * z2[j]
        for i in range(nw):
            K4h = npmin(K4h, k4w[i, j] * w2[i, j])
        half = fac[F_HALF, j]
        supV2 = npmax(abs(d2V[j]) + half * abs(d3V[j]), abs(d2V[j + 1]) + half * abs(d3V[j + 1]))
        supV2 = supV2 + K4h
        Vd0a, Vd0b = Vd[j] - V0, Vd[j + 1] - V0
        h, h2_8 = fac[F_H, j], fac[F_H2_8, j]
        Vrmax = npmax(Vr[j], Vr[j + 1])
        for i in range(nc):
            alpha, kappa_b = co[CO_ALPHA, i], co[CO_KAPPA_B, i]
            q = (alpha * supV2 + co[CO_KAPPA_B2, i] * Vd0a) * h2_8
            dsa = alpha * dV[j] - kappa_b * Vd0a
            dsb = alpha * dV[j + 1] - kappa_b * Vd0b
            la = co[CO_CG, i] * Da * root[j]
            lb = co[CO_CG, i] * Db * root[j + 1]
            dl = (lb - la) / h
            sa = s[i, j] + la
            sb = s[i, j + 1] + lb
            up = npmax(npmax(sa, sa + half * (dsa + dl) + q), npmax(sb, sb - half * (dsb + dl) + q))
            scale = alpha * abs(V[j]) + co[CO_ABS_KAPPA, i] * Vd[j] + la
            ub[i, j] = up + npmax(safety * scale, 2.0 * abs(alpha) * Vrmax)
    return gmax, ub


@njit(cache=True)
def batch_rows(
    P: np.ndarray, PA: np.ndarray, P2: np.ndarray, PA2: np.ndarray, z: np.ndarray,
    Phi: np.ndarray, a: np.ndarray, wa: np.ndarray, grow: np.ndarray, delta: float,
    Q5: np.ndarray, absG0: np.ndarray, G_err: np.ndarray, Vr_factor: float,
) -> tuple[np.ndarray, ...]:  # fmt: skip
    """flow.LinearFlow.batch's rows after its times (for n < 8, where _linalg.row_sums
    adds in order): the states Z and Φ from the stacked powers P, PA (count + 1 of them)
    and P2, PA2 (the tail's, from the last), the forms F (a row per point, as the
    reference's before its transpose), ‖Φ‖∞, d_e (``grow``: the ν-term, empty where
    ν = 0), V's rounding bound and the weights' ‖W z‖², the first point's own values
    (``a``: the state layout's point fields, ``wa``) in place of its recomputation."""
    N = z.shape[0]
    n = Phi.shape[0]
    c1 = P.shape[0] // N  # count + 1
    tail = P2.shape[0] // N
    m1 = c1 + tail
    Z = np.empty((m1, N))
    Z[:c1] = (P @ z).reshape(c1, N)
    Ph = np.empty((m1, n, n))
    Ph[:c1] = (PA @ Phi).reshape(c1, n, n)
    if tail:
        Z[c1:] = (P2 @ np.ascontiguousarray(Z[c1 - 1])).reshape(tail, N)
        Ph[c1:] = (PA2 @ np.ascontiguousarray(Ph[c1 - 1])).reshape(tail, n, n)
    ZZ = np.empty((m1, N * N))
    for k in range(m1):
        for i in range(N):
            for j in range(N):
                ZZ[k, i * N + j] = Z[k, i] * Z[k, j]
    F = ZZ @ Q5
    F[0, 0], F[0, 1], F[0, 2], F[0, 3], F[0, 4] = a[S_V], a[S_DV], a[S_D2V], a[S_D3V], a[S_Z2]
    Phi_inf = np.empty(m1)
    de = np.empty(m1)
    for k in range(m1):
        top = 0.0
        for i in range(n):
            s = abs(Ph[k, i, 0])
            for j in range(1, n):
                s += abs(Ph[k, i, j])
            top = s if i == 0 else npmax(top, s)
        Phi_inf[k] = top
    Phi_inf[0] = a[S_PHI_INF]
    for k in range(m1):
        de[k] = Phi_inf[k] * delta + grow[k] if grow.shape[0] > 0 else Phi_inf[k] * delta
    de[0] = a[S_DE]
    Vr = (np.abs(ZZ) @ absG0) * Vr_factor
    Vr[0] = a[S_VR]
    nw = F.shape[1] - 5
    w2 = np.empty((nw, m1))
    for i in range(nw):
        for k in range(m1):
            w2[i, k] = F[k, 5 + i] + G_err[i] * F[k, 4]
        w2[i, 0] = wa[i]
    return Z, Ph, F, Phi_inf, de, Vr, w2


@njit(cache=True)
def product(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A @ B as the kernels form it (numba's BLAS calls, through scipy's BLAS), for jit's
    probe that the kernels' products are numpy's bit for bit."""
    return A @ B


#: the kernels called from Python (:func:`bitrate_etc._numba.ready` asks numba's cache
#: for each)
ENTRY_POINTS = (batch_bounds, batch_rows, point_into, product, refine_loop)
