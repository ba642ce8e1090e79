"""The real block-diagonal (modal) form of A and the modal design constants.

A = T J T⁻¹ with J = diag(J_1, …, J_G) real:

* a simple real eigenvalue λ: the scalar block J_g = [λ];
* a simple complex pair σ ± iω: J_g = [[σ, ω], [−ω, σ]] (columns Re v, Im v), whose
  exponential is e^{στ} times a rotation, so ‖e^{J_g τ}‖₂ = e^{στ} exactly;
* a cluster of repeated (or numerically close) eigenvalues, defective or not: one block,
  the restriction of A to the generalized eigenspace in an orthonormal basis, with its
  exact ‖e^{J_g τ}‖₂ (computed, not bounded by a Jordan-chain formula).

Each block's error is bounded in the 2-norm of its own coordinates; see
``docs/theory/modal-quantizer.md`` for the derivation of the constants used here
(θ_m, c2_m, ν_m) against Lemma IV.1 of the paper. The coding scheme that uses them is
:mod:`bitrate_etc.coding.modal`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from . import bounds as bd
from ._linalg import FloatArray, Memo, two_norm_2x2, two_norms_2x2
from .errors import InfeasibleDesign

__all__ = ["ModalForm", "modal_constants", "modal_form"]

#: T is refused above this condition number: the bound ‖x_e‖₂ ≤ ‖T‖₂ ‖d‖₂ would be loose
#: by up to κ(T) and the block decomposition numerically meaningless.
KAPPA_MAX = 1e8


@dataclass(frozen=True, eq=False)
class ModalForm:
    """A = T J T⁻¹, J block diagonal; ``blocks[g]`` is the slice of block g."""

    T: FloatArray
    Tinv: FloatArray
    J: FloatArray
    blocks: tuple[tuple[int, int], ...]  # (start, stop)
    kinds: tuple[str, ...]  # "real", "complex", "cluster"
    mu: tuple[float, ...]  # log-norm μ₂(J_g) = λ_max((J_g + J_gᵀ)/2): ‖e^{J_g τ}‖₂ ≤ e^{μ_g τ}
    normT: float
    normTinv: float
    rows_Tinv: tuple[float, ...]  # ‖(T⁻¹)_g‖₂ (rows of block g): ‖(T⁻¹ v)_g‖₂ ≤ this · ‖v‖₂
    rows_Tinv_l1: tuple[float, ...]  # √Σ_{i∈g} ‖(T⁻¹)_i‖₁²: max over ‖x‖∞ ≤ 1 of ‖(T⁻¹x)_g‖₂

    @property
    def kappa(self) -> float:
        return self.normT * self.normTinv

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(b - a for a, b in self.blocks)

    @property
    def G(self) -> int:
        return len(self.blocks)

    def block_norms(self, Phi: FloatArray) -> FloatArray:
        """‖e^{J_g τ}‖₂ for every block, from Φ = e^{Aτ} (e^{Jτ} = T⁻¹ Φ T)."""
        Y = self.Tinv @ Phi @ self.T
        out = np.empty(self.G)
        for g, (a, b) in enumerate(self.blocks):
            out[g] = _block_norm(Y[a:b, a:b])
        return out

    def block_norms_rows(self, Phis: FloatArray) -> FloatArray:
        """:meth:`block_norms` of every Φ of a stack (R, n, n): an (R, G) array."""
        Y = self.Tinv @ Phis @ self.T
        out = np.empty((Phis.shape[0], self.G))
        for g, (a, b) in enumerate(self.blocks):
            if b - a == 1:
                out[:, g] = np.abs(Y[:, a, a])
            elif b - a == 2:
                out[:, g] = two_norms_2x2(Y[:, a:b, a:b])
            else:
                out[:, g] = np.linalg.norm(Y[:, a:b, a:b], 2, axis=(1, 2))
        return out

    def block_expm_norms(self, tau: float) -> FloatArray:
        """‖e^{J_g τ}‖₂ computed from the blocks themselves."""
        out = np.empty(self.G)
        for g, (a, b) in enumerate(self.blocks):
            out[g] = _block_norm(expm(self.J[a:b, a:b] * tau))
        return out


def _block_norm(Y: FloatArray) -> float:
    """‖Y‖₂ of a square block: |y| for 1×1, the closed form for 2×2 (a complex pair, a
    Jordan pair: :func:`~bitrate_etc._linalg.two_norm_2x2`), LAPACK's SVD beyond (its
    largest singular value, which is what ``np.linalg.norm(Y, 2)`` returns, without its
    axis handling)."""
    m = Y.shape[0]
    if m == 1:
        return abs(float(Y[0, 0]))
    if m == 2:
        return two_norm_2x2(float(Y[0, 0]), float(Y[0, 1]), float(Y[1, 0]), float(Y[1, 1]))
    return float(np.linalg.svd(Y, compute_uv=False)[0])


def _clusters(lam: np.ndarray, tol: float) -> list[list[int]]:
    """Group eigenvalues closer than ``tol`` (conjugates stay together)."""
    n = lam.size
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if abs(lam[i] - lam[j]) <= tol or abs(lam[i] - np.conj(lam[j])) <= tol:
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return list(groups.values())


def modal_form(A: FloatArray, *, rtol: float = 1e-4) -> ModalForm:
    """The real block-diagonal form of ``A`` (see the module docstring).

    Raises :class:`InfeasibleDesign` when T is ill-conditioned (κ(T) > 1e8).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    scale = max(1.0, float(np.max(np.abs(lam))))
    tol = rtol * scale
    cols: list[FloatArray] = []
    kinds: list[str] = []
    blocks: list[tuple[int, int]] = []
    # order: by real part, then imaginary part (deterministic)
    groups = _clusters(lam, tol)
    groups.sort(key=lambda g: (float(np.mean(lam[g].real)), float(np.max(np.abs(lam[g].imag)))))
    start = 0
    for g in groups:
        ev = lam[g]
        m = len(g)
        if m == 1 and abs(ev[0].imag) <= tol:
            w, V = np.linalg.eig(A)
            i = int(np.argmin(np.abs(w - ev[0])))
            v = np.real(V[:, i])
            v = v / np.linalg.norm(v)
            if v[int(np.argmax(np.abs(v)))] < 0:
                v = -v
            cols.append(v[:, None])
            kinds.append("real")
        elif m == 2 and abs(ev[0].imag) > tol and abs(ev[0] - np.conj(ev[1])) <= tol:
            w, V = np.linalg.eig(A)
            target = ev[0] if ev[0].imag > 0 else ev[1]
            i = int(np.argmin(np.abs(w - target)))
            v = V[:, i]
            # normalize the phase so that Re v ⟂ Im v (both columns then well scaled)
            a, b = np.real(v), np.imag(v)
            ang = 0.5 * math.atan2(2 * float(a @ b), float(a @ a - b @ b))
            v = v * np.exp(-1j * ang)
            Tg = np.column_stack([np.real(v), np.imag(v)])
            Tg = Tg / np.linalg.norm(Tg, 2)
            cols.append(Tg)
            kinds.append("complex")
        else:
            # generalized eigenspace of the cluster: null space of Π (A − λ I)^m (real)
            Pm = np.eye(n, dtype=complex)
            for e in ev:
                Pm = Pm @ (A - e * np.eye(n))
            # the m right singular vectors of the smallest singular values span it; they
            # must be clearly separated from the rest (else the cluster is not isolated)
            _u, sv, vt = np.linalg.svd(np.real(Pm))
            Ns = vt[n - m :].T
            if m < n and not sv[n - m - 1] > 1e3 * sv[n - m]:
                raise InfeasibleDesign(
                    f"modal quantizer: the cluster of eigenvalues {np.round(ev, 6).tolist()} "
                    "is not separated from the rest of the spectrum (singular values "
                    f"{sv[n - m - 1]:.3g} vs {sv[n - m]:.3g}); use "
                    '`quantizer.kind = "hypercube"` for this plant',
                    parameter="quantizer.kind",
                    rule="real block-diagonal form",
                )
            cols.append(Ns)
            kinds.append("cluster")
        blocks.append((start, start + m))
        start += m
    T = np.hstack(cols)
    s = np.linalg.svd(T, compute_uv=False)
    kappa = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if not kappa <= KAPPA_MAX:
        raise InfeasibleDesign(
            f"modal quantizer: the block-diagonalizing T has condition number {kappa:.3g} > "
            f"{KAPPA_MAX:.0e} (eigenvalues {np.round(lam, 6).tolist()} are too close to "
            "separate reliably); cluster them with a larger `rtol` or use "
            '`quantizer.kind = "hypercube"`',
            parameter="quantizer.kind",
            rule="real block-diagonal form",
        )
    Tinv: FloatArray = np.asarray(np.linalg.inv(T), dtype=float)
    J = Tinv @ A @ T
    off = J.copy()
    for lo, hi in blocks:
        off[lo:hi, lo:hi] = 0.0
    resid = float(np.max(np.abs(off))) if n else 0.0
    if resid > 1e-8 * max(1.0, float(np.max(np.abs(A)))) * max(1.0, kappa):
        raise InfeasibleDesign(
            f"modal quantizer: T⁻¹AT is not block diagonal (off-block residual {resid:.3g})",
            parameter="quantizer.kind",
            rule="real block-diagonal form",
        )
    J = J - off  # drop the rounding outside the blocks (it is ≤ resid)
    mu = []
    rows2 = []
    rows1 = []
    for gi, (lo, hi) in enumerate(blocks):
        Jg = J[lo:hi, lo:hi]
        if kinds[gi] == "complex":  # make it exactly [[σ, ω], [−ω, σ]]
            sig = 0.5 * (Jg[0, 0] + Jg[1, 1])
            om = 0.5 * (Jg[0, 1] - Jg[1, 0])
            J[lo:hi, lo:hi] = np.array([[sig, om], [-om, sig]])
            Jg = J[lo:hi, lo:hi]
        mu.append(float(np.max(np.linalg.eigvalsh(0.5 * (Jg + Jg.T)))))
        rows2.append(float(np.linalg.norm(Tinv[lo:hi, :], 2)))
        rows1.append(float(math.sqrt(float(np.sum(np.sum(np.abs(Tinv[lo:hi, :]), axis=1) ** 2)))))
    return ModalForm(
        T=T,
        Tinv=Tinv,
        J=J,
        blocks=tuple(blocks),
        kinds=tuple(kinds),
        mu=tuple(mu),
        normT=float(s[0]),
        normTinv=float(1.0 / s[-1]),
        rows_Tinv=tuple(rows2),
        rows_Tinv_l1=tuple(rows1),
    )


def modal_growth_rate(form: ModalForm) -> float:
    """μ̄ = max(max_g μ₂(J_g), 1e-9): every block grows no faster than e^{μ̄ τ}.

    Clamped to a tiny positive value so that (e^{μ̄τ} − 1)/μ̄ and w + θ stay well defined.
    """
    return max(max(form.mu), 1e-9)


def modal_nu(form: ModalForm, nu: float, n: int) -> float:
    """ν_m = ‖T‖₂ ‖(‖(T⁻¹)_g‖₂ ν)_g‖₂ / √n: the disturbance rate in numerator units."""
    return form.normT * float(np.linalg.norm(np.array(form.rows_Tinv))) * nu / math.sqrt(n)


def modal_constants(k: bd.LemmaConstants, form: ModalForm) -> bd.LemmaConstants:
    """The Lemma IV.1 constants for the modal scheme (docs/theory/modal-quantizer.md).

    ‖A‖₂ → μ̄ (θ_m = μ̄ + β/2 and the exponent of the c2 term), ν → ν_m,
    c2_m = W ν_m / (c μ̄ √V0), and ‖e^{Aτ}‖∞ → max_g ‖e^{J_g τ}‖₂ (the growth of ‖d‖₂).
    c, c1, W, w are unchanged.
    """
    mubar = modal_growth_rate(form)
    nu_m = modal_nu(form, k.nu, k.n)
    c2 = 0.0 if k.nu == 0 else k.W / (k.c * mubar) * nu_m / math.sqrt(k.V0)

    def growth(tau: float) -> float:
        return float(np.max(form.block_expm_norms(tau)))

    return dataclasses.replace(
        k,
        theta=mubar + k.beta / 2.0,
        normA=mubar,
        nu=nu_m,
        c2=c2,
        growth=Memo(growth, 4096),
    )
