"""What a coding scheme provides to the loop (the pluggable part of issue 6).

A scheme lives on :attr:`bitrate_etc.design.Design.coding`. ``None`` is the paper's
hypercube quantizer (13), whose arithmetic stays inline in ``flow``, ``events``,
``coding.endpoints`` and ``simulate`` exactly as reviewed, so that the paper path keeps
its event times and packets bit for bit. Any other scheme implements :class:`CodingScheme`
(today: :class:`bitrate_etc.coding.modal.ModalScheme`); the loop then calls it for:

* the per-transmission state δ (here: a vector of per-block bounds) and its initial value
  from the paper's common knowledge d_e(t0);
* the ε-numerator N (ε = N / (c √V_d)) from the block norms of Φ = e^{A(t − t_k)}, δ, τ;
* upper bounds of N and of the best-allocation numerator over a detector step (they must
  stay true upper bounds over the whole step, so that no crossing is missed);
* the bit allocation meeting the trigger's post-transmission condition, within n·p̄ bits;
* quantize / decode and the post-transmission state;
* its packets (header included), parsed by the decoder from bytes alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from .._linalg import FloatArray

__all__ = ["CodingScheme"]


class CodingScheme(Protocol):
    name: str
    G: int
    sizes: tuple[int, ...]
    form: Any  # exposes block_norms(Phi) -> FloatArray

    def initial(self, de0: float) -> FloatArray: ...

    def bounds(self, gn: FloatArray, delta: FloatArray, tau: float) -> FloatArray: ...

    def numerator(self, d: FloatArray) -> float: ...

    def sup_bounds(
        self, gna: FloatArray, gnb: FloatArray, delta: FloatArray, tau_b: float, h: float
    ) -> FloatArray: ...

    def best(self, d: FloatArray, budget: int, weights: FloatArray | None = None) -> float: ...

    def delayed_weights(self, T_M: float) -> FloatArray: ...

    def allocate(
        self,
        d: FloatArray,
        target: float,
        budget: int | None,
        weights: FloatArray | None = None,
        *,
        fill: bool = False,
    ) -> tuple[tuple[int, ...] | None, float]: ...

    def post(self, d: FloatArray, alloc: Sequence[int]) -> FloatArray: ...

    def encode(
        self, x: FloatArray, center: FloatArray, d: FloatArray, alloc: Sequence[int]
    ) -> tuple[list[int], float]: ...

    def decode(
        self, indices: Sequence[int], center: FloatArray, d: FloatArray, alloc: Sequence[int]
    ) -> FloatArray: ...
