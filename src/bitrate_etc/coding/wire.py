"""The wire format: cell indices ↔ bytes, nothing else.

Packet = header ‖ payload.

* **Header** (``HEADER_BITS`` = 8 bits): one unsigned byte, p_k (1..255), the number of
  bits per coordinate. The decoder cannot infer p_k (the encoder chooses it from the
  state), so the packet must carry it (notes for implementers, item 4). The paper's bit
  count n·p_k leaves the header out; bitrate-etc reports header bits apart.
* **Payload**: for each coordinate i = 1..n in order, its cell index written as p_k
  bits, most significant bit first; the n fields concatenated and padded with zero bits
  to a whole number of bytes. The payload of n·p_k bits thus takes ⌈n·p_k / 8⌉ bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["HEADER_BITS", "Packet", "pack_fields", "unpack_fields"]

HEADER_BITS = 8


def pack_fields(values: Sequence[int], widths: Sequence[int]) -> bytes:
    """Concatenate unsigned ``values`` of the given bit ``widths`` (MSB first), zero-padded."""
    if len(values) != len(widths):
        raise ValueError(f"{len(values)} values but {len(widths)} widths")
    acc = 0
    total = 0
    for v, w in zip(values, widths, strict=True):
        if w < 0 or v < 0 or v >= (1 << w):
            raise ValueError(f"value {v} does not fit in {w} bits")
        acc = (acc << w) | v
        total += w
    pad = (-total) % 8
    acc <<= pad
    return acc.to_bytes((total + pad) // 8, "big")


def unpack_fields(data: bytes, widths: Sequence[int]) -> list[int]:
    """Inverse of :func:`pack_fields`; the padding bits must be zero."""
    total = sum(widths)
    nbytes = (total + 7) // 8
    if len(data) != nbytes:
        raise ValueError(f"payload has {len(data)} bytes; {total} bits need {nbytes}")
    acc = int.from_bytes(data, "big")
    pad = nbytes * 8 - total
    if acc & ((1 << pad) - 1):
        raise ValueError("non-zero padding bits in the payload")
    acc >>= pad
    out: list[int] = []
    for w in reversed(widths):
        out.append(acc & ((1 << w) - 1))
        acc >>= w
    return out[::-1]


@dataclass(frozen=True)
class Packet:
    """One transmission as it travels: ``p`` bits per coordinate and the cell indices."""

    p: int
    indices: tuple[int, ...]

    @property
    def payload_bits(self) -> int:
        """n·p_k, the paper's count."""
        return self.p * len(self.indices)

    def payload(self) -> bytes:
        return pack_fields(self.indices, [self.p] * len(self.indices))

    def to_bytes(self) -> bytes:
        if not 1 <= self.p <= 255:
            raise ValueError(f"p must lie in [1, 255]; got {self.p}")
        return bytes([self.p]) + self.payload()

    @classmethod
    def from_bytes(cls, data: bytes, n: int) -> Packet:
        """Parse a packet for a plant of dimension ``n`` (known to both ends)."""
        if len(data) < 1:
            raise ValueError("empty packet")
        p = data[0]
        if p == 0:
            raise ValueError("bad header: p = 0 (a packet carries at least 1 bit per coordinate)")
        return cls(p=p, indices=tuple(unpack_fields(data[1:], [p] * n)))
