"""The layouts of the arrays the compiled kernels (:mod:`bitrate_etc._jit_kernels`) take:
the positions of each packed quantity, shared by the modules that pack them
(:mod:`bitrate_etc.jit`, :class:`bitrate_etc.flow.StepFactors`,
:class:`bitrate_etc.events._Coef`) and the kernels that read them. numba reads these
module-level integers as compile-time constants."""

from __future__ import annotations

from .bounds import NU_LOG_DOMAIN

__all__ = ["NU_LOG_DOMAIN"]  # with the positions below

#: the flow's scalars in jit.FlowData.cst
(
    C_BETA, C_V0, C_VD0, C_T0, C_NU, C_NORMA, C_NORMA_INF, C_NORMA2_INF, C_NORMM_INF,
    C_NORM_H4, C_MU, C_VR_FACTOR, C_REACH_MAX,
) = range(13)  # fmt: skip
CST = 13
#: the refinement's state vector (refine_loop's ``st``): the point's fields (the first
#: P_FIELDS: t .. Vr), then the loop's
(
    S_T, S_V, S_DV, S_D2V, S_D3V, S_Z2, S_PHI_INF, S_VD, S_DE, S_IMAX, S_VR,
    S_T_HI, S_STEPS, S_BOOST, S_CAP, S_IT,
) = range(16)  # fmt: skip
STATE = 16
P_FIELDS = 11
#: why refine_loop handed an iteration to the reference: it did not (found, or no
#: iteration left); a NaN row sum of Φ; a ν-term near the log domain; a step beyond the
#: Taylor polynomial's reach; a step the certificate's first bound refuses
HAND_NONE, HAND_NAN, HAND_NU, HAND_EXPM, HAND_REFUSED = range(5)
#: the rows of StepFactors.per_step (a column per step of the batch)
F_HALF, F_H2_8, F_EXP_HALF, F_Q_RATIO, F_K4, F_H = range(6)
STEP_ROWS = 6
#: the rows of events._Coef.rows (a column per condition)
CO_ALPHA, CO_KAPPA, CO_CG, CO_ABS_KAPPA, CO_KAPPA_B, CO_KAPPA_B2 = range(6)
COEF_ROWS = 6
#: :attr:`LinearFlow.compiled <bitrate_etc.flow.LinearFlow.compiled>` of a flow the
#: compiled kernels do not serve
UNUSED = "unused"
