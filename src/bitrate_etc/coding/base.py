"""The contract between the loop and a coding scheme.

A coding scheme decides what the encoder and the decoder keep about the encoding error
x_e = x − x̂, how that knowledge grows between transmissions, how many bits a
transmission spends and what goes on the wire. The loop (:mod:`bitrate_etc.loop`),
the event detector (:mod:`bitrate_etc.events`), the flows, the endpoints
(:mod:`bitrate_etc.coding.endpoints`) and the time-triggered baseline call a scheme only
through :class:`CodingScheme`; nothing else branches on which scheme runs.

Schemes are registered by name (:func:`bitrate_etc.coding.register`), the value of
``[quantizer] kind`` in an experiment file. A new scheme is one module that subclasses
:class:`CodingScheme` plus one :func:`~bitrate_etc.coding.register` call
(docs/architecture.md shows one).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from .._linalg import FloatArray
from ..bounds import PostCondition
from .quantizer import P_MAX

if TYPE_CHECKING:
    from ..conditions import Condition
    from ..policies import BitPolicy

__all__ = [
    "Allocation",
    "BestSpec",
    "BitRequest",
    "CodingScheme",
    "Encoded",
    "NoAllocation",
    "ThresholdCoding",
    "ThresholdDecoder",
    "ThresholdSensor",
    "bits_of",
    "wire_stop",
]

#: δ, what both ends keep about the error after a transmission: a float for the hypercube
#: (the half-width of (12b)), an array for schemes with one bound per group of coordinates
Bound = Any


class NoAllocation(Exception):
    """No allocation meets the trigger's post-transmission condition at this transmission.

    Raised by :meth:`CodingScheme.allocate`; the loop stops the run with ``name``, ``rule``
    and ``message`` as its monitor (``"bits_exist"``: a guarantee broke;
    ``"wire_format"``: a documented limit of the packet format)."""

    def __init__(self, name: str, rule: str, message: str) -> None:
        super().__init__(message)
        self.name, self.rule, self.message = name, rule, message


@dataclass(frozen=True)
class BitRequest:
    """What the loop knows when transmission ``k`` fires at ``t`` (sensor side).

    ``cond`` is the trigger's post-transmission condition
    (:func:`bitrate_etc.bounds.post_condition`), ``root`` = c √V_d(t_k) (ε = N / root),
    ``budget`` = n·p̄ bits (``None``: the finite trigger, unbounded), ``eps`` = ε(t_k^-),
    ``b`` = b(t_k)."""

    k: int
    t: float
    reason: str
    trigger: str
    b: float
    eps: float
    root: float
    cond: PostCondition
    budget: int | None
    pbar: int | None
    policy: BitPolicy
    history: tuple[int, ...]
    #: the best-allocation weights of the delayed trigger (:meth:`CodingScheme.best_weights`)
    weights: FloatArray | None = None


@dataclass(frozen=True)
class Allocation:
    """The bits of one transmission.

    ``alloc``: bits per coordinate, one entry per group the scheme codes apart (the
    hypercube: one group of n coordinates); ``p``: the bits per coordinate reported as
    p_k (the largest entry); ``p_lower``: the fewest the guarantee allows (p̲_k); ``bits``:
    the payload bits."""

    alloc: tuple[int, ...]
    p: int
    p_lower: int
    bits: int


@dataclass(frozen=True)
class Encoded:
    """The encoder's side of a quantization: the cell indices, the error left after the
    centroids (x(t_k) − z_D,k, to its own relative precision) and, if the error was
    outside the box beyond rounding, by how much."""

    indices: tuple[int, ...]
    residual: FloatArray
    excess: float | None


class CodingScheme(ABC):
    """A coding scheme: the contract for implementers, in the order the loop uses it.

    Both ends hold the same scheme object, built from the common knowledge only (A, ν,
    the channel): the decoder never reads the plant state.

    1. **Bounds.** :meth:`initial` gives δ(t0) from ‖x_e(t0)‖∞ ≤ d_e(t0). Between
       transmissions the quantization box at t is :meth:`box` (Φ = e^{A(t − t_k)}, δ,
       τ = t − t_k), and :meth:`numerator` maps a box to the ε-numerator N, the quantity
       in ε = N / (c √V_d) of (16) (the paper's d_e(t) of (26a) for the hypercube).
    2. **Detector.** :meth:`point_values` gives N (and, with :attr:`uses_best`, the N that
       the best use of n·p̄ bits would leave) at one point of the flow;
       :meth:`step_sup` upper bounds of both over a step [t_a, t_b] from its ends: they
       must hold over the whole step, so that the certified detector never misses a
       crossing. :meth:`rows_numerator` is N on the output grid.
       :attr:`batched` declares that N = ‖Φ‖∞ δ + ν-term (the batched certificate of
       :mod:`bitrate_etc.events` applies).
    3. **Trigger.** :meth:`channel_condition` is the channel trigger ("n·p̄ bits no
       longer meet the post-transmission condition") as an affine
       :class:`~bitrate_etc.triggers.Condition`; :meth:`post_growth` is the growth over
       T_M that the delayed post-transmission condition (29) weighs ψ with.
    4. **Bits.** :meth:`allocate` chooses the bits meeting the post-transmission
       condition (or raises :class:`NoAllocation`); :meth:`check_policy` refuses the bit
       policies the scheme does not support.
    5. **Quantize.** :meth:`encode` (sensor), :meth:`decode` (both ends), :meth:`post`
       (δ after the transmission).
    6. **Wire.** :meth:`pack` / :meth:`unpack`: a packet is bytes, header included; the
       header is :attr:`header_bytes` long; :meth:`payload_bits` counts the payload.
    7. **Monitors.** :meth:`inf_bound_rows` bounds ‖x_e‖∞ on the output rows: the
       trajectory's ``de`` column, which the ``encoding_error`` monitor checks against
       ``xe_inf`` (with :attr:`inf_needs_boxes`, the loop passes every row's box data).
    8. **Baseline.** :meth:`periodic_alloc` and :meth:`initial_alloc` size the
       time-triggered loop of :mod:`bitrate_etc.timetriggered`.
    9. **Own thresholds** (the :attr:`threshold_trigger` capability, :class:`ThresholdCoding`):
       the sensor triggers on the true error against thresholds of the scheme, packets
       queue behind the one in flight and the channel's delay is unknown to both ends; the
       loop then runs its threshold path (items 2-6 are not called; items 1 and 7 give the
       ``encoding_error`` monitor its bound).
    """

    #: the registered name (``[quantizer] kind``)
    name: ClassVar[str]
    #: capability: N = ‖e^{Aτ}‖∞ δ + ν-term, so the batched detector applies
    batched: ClassVar[bool] = False
    #: capability: the channel condition needs the best-allocation numerator at each point
    uses_best: ClassVar[bool] = False
    #: capability: the scheme needs the exact (exosystem) flow
    needs_exact_flow: ClassVar[bool] = False
    #: capability: the scheme triggers on the true error against its own thresholds over a
    #: channel of unknown delay (item 9: it is a :class:`ThresholdCoding` too)
    threshold_trigger: ClassVar[bool] = False
    #: capability: :meth:`inf_bound_rows` reads the rows' boxes (Φ, δ, τ), not only N
    inf_needs_boxes: ClassVar[bool] = False
    #: bytes of the packet header
    header_bytes: int

    n: int

    # 1. bounds ---------------------------------------------------------------------
    @abstractmethod
    def initial(self, de0: float) -> Bound:
        """δ(t0) from the common knowledge ‖x_e(t0)‖∞ ≤ d_e(t0)."""

    @abstractmethod
    def box(self, Phi: FloatArray, delta: Bound, tau: float) -> Bound:
        """The quantization box at τ = t − t_k after the transmission that left δ."""

    @abstractmethod
    def numerator(self, box: Bound) -> float:
        """The ε-numerator N of a box."""

    def range_end(self) -> tuple[float, str]:
        """The τ = t − t_k at which the box's ν-term reaches
        :data:`~bitrate_etc.bounds.NU_TERM_MAX` (:func:`~bitrate_etc.bounds.nu_term_end`;
        ``inf``: never), and what that term is, for the ``binary64_range`` stop of a run
        whose trigger has not fired by then."""
        return math.inf, ""

    # 2. detector -------------------------------------------------------------------
    @abstractmethod
    def point_values(
        self, Phi: FloatArray, Phi_inf: float, delta: Bound, tau: float, best: BestSpec | None
    ) -> tuple[float, float, Any]:
        """(N, N of the best allocation or 0.0, auxiliary data for :meth:`step_sup`)."""

    @abstractmethod
    def step_sup(
        self, a: Any, b: Any, delta: Bound, tau_b: float, h: float, best: BestSpec | None
    ) -> tuple[float, float]:
        """Upper bounds of (N, best N) over the step from point ``a`` to ``b`` (length h)."""

    @abstractmethod
    def rows_numerator(
        self, Phis: FloatArray, deltas: Sequence[Bound], counts: Sequence[int], taus: FloatArray
    ) -> FloatArray:
        """N on output rows: ``counts[s]`` rows after segment s with δ = ``deltas[s]``."""

    # 3. trigger --------------------------------------------------------------------
    @abstractmethod
    def channel_condition(self, cond: PostCondition, pbar: int) -> Condition:
        """The channel trigger of (23)/(28) for this scheme."""

    @abstractmethod
    def post_growth(self, growth_T_M: float) -> float:
        """The factor on ψ in (29): ‖e^{A T_M}‖∞ (``growth_T_M``) unless the scheme folds
        its growth over T_M into ψ."""

    def best_weights(self, trigger: str, T_M: float) -> FloatArray | None:
        """Weights of the best-allocation numerator (the delayed trigger's look-ahead)."""
        return None

    # 4. bits -----------------------------------------------------------------------
    @abstractmethod
    def allocate(self, box: Bound, req: BitRequest) -> Allocation:
        """The bits of this transmission (raise :class:`NoAllocation` if none exists)."""

    def check_policy(self, bits: Any) -> None:  # noqa: B027 (every policy, unless refused)
        """Raise :class:`~bitrate_etc.errors.InvalidExperiment` for an unsupported policy."""

    # 5. quantize -------------------------------------------------------------------
    @abstractmethod
    def encode(self, error: FloatArray, box: Bound, alloc: Sequence[int]) -> Encoded:
        """Quantize the encoding error x(t_k) − x̂(t_k^-) in ``box``."""

    @abstractmethod
    def decode(
        self, indices: Sequence[int], center: FloatArray, box: Bound, alloc: Sequence[int]
    ) -> FloatArray:
        """The centroid: the controller's x̂(t_k) from the indices and x̂(t_k^-)."""

    @abstractmethod
    def post(self, box: Bound, alloc: Sequence[int]) -> Bound:
        """δ just after quantizing ``box`` with ``alloc``."""

    # 6. wire -----------------------------------------------------------------------
    @abstractmethod
    def pack(self, alloc: Sequence[int], indices: Sequence[int]) -> bytes:
        """The packet: header, then payload."""

    @abstractmethod
    def unpack(self, data: bytes) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(alloc, indices) of a packet; ``ValueError`` for malformed bytes."""

    @abstractmethod
    def payload_bits(self, alloc: Sequence[int]) -> int:
        """Payload bits of an allocation."""

    def delay_argument(self, alloc: Sequence[int]) -> float:
        """The bits per coordinate the channel's Δ(p) is evaluated at: payload bits / n."""
        return self.payload_bits(alloc) / self.n

    # 7. monitors -------------------------------------------------------------------
    #: how :meth:`inf_bound_rows` bounds ‖x_e‖∞, for the ``encoding_error`` monitor's
    #: message (empty: d_e(t) of (12), (26a), the monitor's rule itself)
    inf_bound_text: ClassVar[str]

    @abstractmethod
    def inf_bound_rows(
        self,
        N: FloatArray,
        Phis: FloatArray,
        deltas: Sequence[Bound],
        counts: Sequence[int],
        taus: FloatArray,
    ) -> FloatArray:
        """A bound on ‖x_e‖∞ on output rows (the trajectory's d_e(t)), from the rows'
        ε-numerator N and, as for :meth:`rows_numerator`, their Φ, δ per segment and τ
        (filled only when the scheme declares :attr:`inf_needs_boxes`)."""

    def rows_columns(
        self, Phis: FloatArray, deltas: Sequence[Bound], counts: Sequence[int], taus: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The trajectory's N and d_e columns on output rows from their boxes:
        :meth:`rows_numerator`, then :meth:`inf_bound_rows` from it (a scheme whose two
        share their work computes it once)."""
        N = self.rows_numerator(Phis, deltas, counts, taus)
        return N, self.inf_bound_rows(N, Phis, deltas, counts, taus)

    # 8. baseline -------------------------------------------------------------------
    @abstractmethod
    def periodic_alloc(self, h: float, beta: float, pbar: int) -> tuple[int, ...] | None:
        """Bits per sample of a loop sampled every h that keeps ε constant (``None``
        beyond p̄ bits per coordinate)."""

    @abstractmethod
    def initial_alloc(self, de0: float, target: float, budget: int) -> tuple[int, ...] | None:
        """The fewest bits that bring N(t0) to ``target`` (``None`` beyond ``budget``)."""


class ThresholdSensor(ABC):
    """The sensor of a threshold scheme (item 9): it reads the true error, keeps a replica
    of the decoder (fed by the acknowledgements: it learns every reception time) and
    says which thresholds are armed."""

    @abstractmethod
    def start(self, t0: float, error: FloatArray) -> bytes:
        """The first packet, sent at t0 (both ends know its send time)."""

    @abstractmethod
    def armed(self) -> FloatArray:
        """1.0 for the thresholds the sensor watches now, 0.0 for the others (one entry
        per threshold of :meth:`ThresholdCoding.ratios`)."""

    @abstractmethod
    def crossed(self, g: int, t_x: float, error: FloatArray) -> bytes:
        """Threshold g is reached at t_x with the encoding error ``error``: its packet
        (g is disarmed until its packet is acknowledged)."""

    @abstractmethod
    def acknowledged(self, packet: bytes, t_c: float) -> None:
        """``packet`` was received at t_c (the acknowledgement): apply it to the replica
        and re-arm its threshold."""

    @abstractmethod
    def xhat(self, t: float) -> FloatArray:
        """The replica's x̂(t) (the ``encoder_decoder_sync`` monitor compares it)."""


class ThresholdDecoder(ABC):
    """The controller of a threshold scheme: bytes and reception times in, x̂ out."""

    received: list[bytes]

    @abstractmethod
    def receive(self, data: bytes, t_c: float) -> FloatArray:
        """The packet ``data`` arrives at t_c: x̂(t_c) after it (:attr:`last_jump` is
        x̂(t_c) − x̂(t_c^-))."""

    @abstractmethod
    def xhat(self, t: float) -> FloatArray:
        """x̂(t) for t at or after the last reception."""

    #: x̂(t_c) − x̂(t_c^-) of the last reception
    last_jump: FloatArray
    #: the threshold of the last packet (``None``: the first packet, sent at t0)
    last_threshold: int | None
    #: the window (a, lo, hi) the decoder placed the last packet's event in: a ≤ t_k ≤ t_c
    #: from its reception history, [lo, hi] after the packet's own timing bits
    last_window: tuple[float, float, float] | None


class ThresholdCoding(ABC):
    """Item 9 of the contract: what the loop's threshold path asks of a scheme with the
    ``threshold_trigger`` capability (a :class:`CodingScheme` too).

    The trigger is r_g(t) ≥ 1 for an armed threshold g, with r_g = :meth:`ratios`; the
    certified detector (:func:`bitrate_etc.events.scan_thresholds`) accepts a step only
    when :meth:`ratio_sup`, an upper bound of every r_g over the whole step from its two
    ends, is below 1, so no crossing is found late; :meth:`ratio_step` only predicts
    step lengths."""

    #: the channel's delay bound γ the scheme was designed for (s)
    gamma: float

    @abstractmethod
    def ratios(self, t: float, error: FloatArray) -> FloatArray:
        """r_g(t) for every threshold, from the encoding error x_e(t)."""

    @abstractmethod
    def ratio_sup(self, t_a: float, r_a: FloatArray, t_b: float, r_b: FloatArray) -> FloatArray:
        """Upper bounds of r_g over [t_a, t_b] from the values at both ends."""

    @abstractmethod
    def ratio_step(self, t: float, r: FloatArray, target: float = 1.0) -> FloatArray:
        """Per threshold, a step after which :meth:`ratio_sup` is predicted to reach about
        ``target`` (a predictor only; 0 where r_g is there already, ``inf`` where it does
        not grow)."""

    def norm_ratios(self) -> tuple[list[FloatArray], FloatArray] | None:
        """Where r_g = ‖W_g x_e‖₂ / (j_g √V_d(t)) for every threshold (V_d of (7)): the rows W_g and
        the scales j_g, for the detector's second-order certificate
        (:class:`bitrate_etc.events.ThresholdCurvature`); ``None``: not of that form."""
        return None

    @abstractmethod
    def threshold_sensor(self) -> ThresholdSensor:
        """A fresh sensor (with its own replica of the decoder)."""

    @abstractmethod
    def threshold_decoder(self) -> ThresholdDecoder:
        """A fresh decoder: it gets bytes and reception times only."""

    def max_transmissions(self, span: float) -> float | None:
        """An upper bound of the packets the scheme sends over ``span`` seconds (its zoom
        packet and every threshold crossing), from its inter-event lower bounds; ``None``
        where the scheme has none. The loop refuses a run whose bound exceeds
        ``simulation.max_transmissions`` before it starts."""
        return None

    @abstractmethod
    def received_bound(self, t_c: float) -> Any:
        """δ after a reception at t_c: what both ends know of the error from then on (its
        ε-numerator is :meth:`CodingScheme.box` of it, with τ = t − t_c)."""

    def bits_per_coordinate(self, alloc: Sequence[int]) -> int:
        """The p_k a transmission record reports for a packet of ``alloc`` (the bits per
        coordinate of its quantized coordinates; 0 when it quantizes none)."""
        return 0

    @abstractmethod
    def residual_bound(self, g: int) -> float:
        """The bound of r_g just after a reception of threshold g's packet (a monitor)."""


@dataclass(frozen=True)
class BestSpec:
    """What the best-allocation numerator needs: the budget n·p̄ and the weights."""

    budget: int
    weights: FloatArray | None


def bits_of(sizes: Sequence[int], alloc: Sequence[int]) -> int:
    """Σ m_g p_g: the payload bits of ``alloc`` over groups of ``sizes`` coordinates."""
    return sum(p * m for p, m in zip(alloc, sizes, strict=True))


def wire_stop(k: int, t_k: float, p: int) -> NoAllocation:
    """Transmission k needs more than :data:`~bitrate_etc.coding.quantizer.P_MAX` bits per
    coordinate: a documented limit of the packet header."""
    return NoAllocation(
        "wire_format",
        f"p_k <= {P_MAX} bits per coordinate (the packet header's byte)",
        f"transmission {k} at t = {t_k:.9g} needs p_k = {p} bits per coordinate, more than "
        f"the {P_MAX} a packet's header carries: d_e(t_k^-) has grown to 2^{p} times "
        "c sqrt(V_d(t_k)) of (20) (with the finite trigger nothing bounds it; the "
        "bounded trigger of Theorem IV.7 keeps p_k <= pbar); the run stops here",
    )
