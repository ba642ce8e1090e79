"""Results: transmissions, the dense trajectory, the monitors and the summary.

All are frozen dataclasses. Numbers written to files use the shortest repr that round
trips (``repr(float)``: at most 17 significant digits), so a reader of
``trajectory.csv`` or ``result.json`` can recompute what the tool computed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ._linalg import FloatArray
from ._version import __version__
from .environment import numerical_environment

if TYPE_CHECKING:
    import control
    import pandas as pd

    from .design import Design

__all__ = [
    "Jump",
    "Monitor",
    "SimulationResult",
    "Status",
    "Summary",
    "Trajectory",
    "Transmission",
]


class Status(StrEnum):
    """How a run ended; the value is what files record, :attr:`meaning` what it says."""

    SUCCESS = "success"
    VIOLATION = "violation"
    STOPPED = "stopped"

    @property
    def meaning(self) -> str:
        return _STATUS_MEANING[self]


_STATUS_MEANING = {
    Status.SUCCESS: "the run reached its horizon and every monitor held",
    Status.VIOLATION: "a monitor found a guarantee of the paper broken",
    Status.STOPPED: "the run ended before its horizon for a documented reason (a "
    "transmission cap, a packet beyond the wire format, binary64's range); its record "
    "and monitors end there, and every guarantee held until then",
}


@dataclass(frozen=True)
class Jump:
    """The loop at a reception r_k, just before and just after x̂ jumps: the augmented
    states z = (x, x_e, w) and the ε-numerators."""

    r: float
    z_pre: FloatArray
    z_post: FloatArray
    de_pre: float
    de_post: float


@dataclass(frozen=True)
class Transmission:
    """The k-th transmission: sent at t_k with n·p_k payload bits, received at r_k."""

    k: int
    t: float
    r: float | None
    p: int
    p_lower: int
    bits: int
    header_bits: int
    reason: str
    payload: str  # hex of the payload (the n fields of p bits, zero padded)
    packet: str  # hex of header + payload, as sent
    b: float  # b(t_k)
    eps_minus: float  # ε(t_k^-)
    de_minus: float  # d_e(t_k^-)
    Vd: float  # V_d(t_k)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Monitor:
    """One guarantee checked on every run: ``worst`` is its largest measure, at ``where``;
    ``first`` the time of its first violation (None when it held, or for a monitor that
    does not date it: then ``where``, if any, is the latest it can have started)."""

    name: str
    rule: str
    ok: bool
    worst: float
    limit: float
    tolerance: float
    where: float | None
    message: str
    first: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: _jsonable(v) for k, v in asdict(self).items()}


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The dense trajectory: a uniform ``flow`` grid plus ``pre``/``post`` rows at each r_k.

    ``de`` is a bound on ‖x_e(t)‖∞ for every coding scheme (the ``encoding_error``
    monitor checks ``xe_inf <= de``); ``N`` is the scheme's ε-numerator,
    ε(t) = N(t) / (c √V_d(t)) of (16): d_e itself for the paper's hypercube, a
    2-norm quantity for the modal and the timing schemes (docs/cli.md, trajectory.csv).
    """

    t: FloatArray
    phase: tuple[str, ...]
    x: FloatArray
    xhat: FloatArray
    V: FloatArray
    Vd: FloatArray
    b: FloatArray
    de: FloatArray
    xe_inf: FloatArray
    #: the scheme's ε-numerator N(t) (``None``: read from a file written without it)
    N: FloatArray | None = None
    #: the encoding error x − x̂ as the flow carried it (to its own relative precision);
    #: ``xe_inf`` is its row maximum. Not written to files (``None`` when read back).
    xe: FloatArray | None = field(default=None, repr=False, compare=False)

    @property
    def columns(self) -> list[str]:
        n = self.x.shape[1]
        return (
            ["t", "phase"]
            + [f"x{i + 1}" for i in range(n)]
            + [f"xhat{i + 1}" for i in range(n)]
            + ["V", "Vd", "b", "de", "xe_inf"]
            + ([] if self.N is None else ["N"])
        )

    def to_csv(self, path: str | Path) -> None:
        n = self.x.shape[1]
        with open(path, "w", encoding="utf-8", newline="") as fh:
            fh.write(",".join(self.columns) + "\n")
            for i in range(self.t.size):
                row = [repr(float(self.t[i])), self.phase[i]]
                row += [repr(float(v)) for v in self.x[i]]
                row += [repr(float(v)) for v in self.xhat[i]]
                row += [
                    repr(float(self.V[i])),
                    repr(float(self.Vd[i])),
                    repr(float(self.b[i])),
                    repr(float(self.de[i])),
                    repr(float(self.xe_inf[i])),
                ]
                if self.N is not None:
                    row.append(repr(float(self.N[i])))
                fh.write(",".join(row) + "\n")
        del n

    def to_pandas(self) -> pd.DataFrame:
        import pandas as pd

        data: dict[str, Any] = {"t": self.t, "phase": list(self.phase)}
        for i in range(self.x.shape[1]):
            data[f"x{i + 1}"] = self.x[:, i]
        for i in range(self.xhat.shape[1]):
            data[f"xhat{i + 1}"] = self.xhat[:, i]
        data.update(V=self.V, Vd=self.Vd, b=self.b, de=self.de, xe_inf=self.xe_inf)
        if self.N is not None:
            data["N"] = self.N
        return pd.DataFrame(data)


@dataclass(frozen=True)
class Summary:
    count: int
    mean_inter_transmission: float  # mean of t_{k+1} - t_k, k >= 1 (the paper's T_k)
    min_inter_transmission: float  # min of t_{k+1} - t_k, k >= 1
    max_inter_transmission: float
    horizon_over_count: float  # (horizon - t0) / count, the other reading of "average"
    first_transmission: float | None
    total_bits: int  # Σ n p_k (the paper's count, headers excluded)
    header_bits: int  # Σ header bits, reported apart
    max_bits: int
    rate_bps: float  # total_bits / (horizon - t0)
    max_performance_ratio: float  # max V/V_d over the rows and the events
    min_inter_reception: float
    status: Status
    steps: int  # certified steps taken by the event detector

    def to_dict(self) -> dict[str, Any]:
        return {k: _jsonable(v) for k, v in asdict(self).items()}


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, np.floating):
        return _jsonable(float(v))
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """What :func:`bitrate_etc.simulate` returns."""

    design: Design
    transmissions: tuple[Transmission, ...]
    trajectory: Trajectory
    monitors: tuple[Monitor, ...]
    summary: Summary
    status: Status
    message: str
    horizon: float
    seed: int | None
    disturbance: dict[str, Any]
    flow: Literal["exact", "numerical"]
    policy: str
    title: str = ""
    received_packets: tuple[bytes, ...] = field(default=(), repr=False)
    #: the event detector's time tolerance, relative to max(1, |t|)
    event_rtol: float = 1e-12
    #: sampled sensing's period (s); ``None``: the sensor saw x continuously
    sensor_period: float | None = None
    #: the send time of every transmission, for schemes whose packets can wait for the
    #: channel (the timing scheme: a packet formed at its event t_k while another is in
    #: flight is sent at that one's reception); empty: every packet is sent at its t_k
    sent: tuple[float, ...] = ()
    #: the numerical environment the run was computed in (Python, numpy, scipy, the BLAS
    #: library and the kernel it ran, the CPU: :func:`bitrate_etc.environment.
    #: numerical_environment`), which decides its rounding and so its trajectory after a
    #: few events
    environment: Mapping[str, Any] = field(default_factory=numerical_environment, repr=False)

    @property
    def success(self) -> bool:
        return self.status == "success"

    # ------------------------------------------------------------------ views
    def times(self) -> FloatArray:
        return np.array([tr.t for tr in self.transmissions])

    def bits(self) -> FloatArray:
        return np.array([tr.bits for tr in self.transmissions], dtype=float)

    def cumulative_bits(self) -> FloatArray:
        return np.cumsum(self.bits())

    def to_pandas(self) -> pd.DataFrame:
        """The transmissions as a DataFrame (the trajectory: ``result.trajectory.to_pandas()``)."""
        import pandas as pd

        return pd.DataFrame(
            [t.to_dict() for t in self.transmissions],
            columns=list(Transmission.__dataclass_fields__),
        )

    def to_control(self) -> control.TimeResponseData:
        """The run as python-control's :class:`control.TimeResponseData`.

        Returns
        -------
        control.TimeResponseData
            ``time`` the trajectory's rows (the uniform grid and the ``pre``/``post`` rows
            at each reception, so a jump of x̂ shows as two rows at one time); ``states``
            x and x̂ (2n of them, labelled ``x1..xn``, ``xhat1..xhatn``); ``outputs`` the
            plant state x (labelled ``x1..xn``); ``inputs`` u = K x̂ (``u1..um``).
            ``sysname`` and ``title`` are the run's title; ``params`` holds the run's
            scalars (status, seed, horizon, quantizer, trigger, transmission count, bits)
            and ``transmissions`` the :class:`Transmission` records, as attributes of the
            response. ``control.time_response_plot(resp)`` draws it and
            ``resp.to_pandas()`` tabulates it.
        """
        import control

        tr = self.trajectory
        n = tr.x.shape[1]
        K = np.asarray(self.design.K, dtype=float)
        u = tr.xhat @ K.T
        x_labels = [f"x{i + 1}" for i in range(n)]
        resp = control.TimeResponseData(
            np.asarray(tr.t, dtype=float),
            np.asarray(tr.x, dtype=float).T,
            states=np.vstack([tr.x.T, tr.xhat.T]),
            inputs=u.T,
            output_labels=x_labels,
            state_labels=x_labels + [f"xhat{i + 1}" for i in range(n)],
            input_labels=[f"u{j + 1}" for j in range(K.shape[0])],
            title=self.title or None,
            sysname=self.title or "bitrate-etc",
            params={
                "status": str(self.status),
                "seed": self.seed,
                "horizon": self.horizon,
                "quantizer": self.design.quantizer,
                "trigger": self.design.trigger,
                "transmissions": self.summary.count,
                "total_bits": self.summary.total_bits,
            },
        )
        resp.transmissions = self.transmissions
        return resp

    def to_dict(self) -> dict[str, Any]:
        return {
            "tool": "bitrate-etc",
            "version": __version__,
            "title": self.title,
            "status": str(self.status),
            "message": self.message,
            "seed": self.seed,
            "horizon": self.horizon,
            "flow": self.flow,
            "event_rtol": self.event_rtol,
            "sensor_period": self.sensor_period,
            "policy": self.policy,
            "disturbance": self.disturbance,
            "design": self.design.to_dict(),
            "summary": self.summary.to_dict(),
            "monitors": [m.to_dict() for m in self.monitors],
            "transmissions": [
                {k: _jsonable(v) for k, v in t.to_dict().items()} for t in self.transmissions
            ],
            **({"sent": list(self.sent)} if self.sent else {}),
            "environment": dict(self.environment),
        }

    def to_json(self, path: str | Path | None = None, *, indent: int = 1) -> str:
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            Path(path).write_text(text + "\n", encoding="utf-8")
        return text
