"""The frame format: what travels in one datagram between sensor and controller.

A frame carries a version, a sequence number, the scheme's packet (its p_k or allocation
in the packet's own header), a CRC-32, optional authentication with a pre-shared key (a truncated
HMAC-SHA256 tag) whose bits are counted in the rates, and the rejection of replayed
sequence numbers. The scheme's packet (which carries p_k or the scheme's allocation in its
own header, :mod:`bitrate_etc.coding.wire`) is the frame's payload, opaque here; its length
is what remains of the datagram after the header and the trailer.

Layout of version 1, all integers unsigned big-endian::

    offset  bytes  field
    0       1      version = 1
    1       1      kind: bits 0-3 the kind code, bit 7 set when a tag is present,
                   bits 4-6 zero
    2       4      seq: the sequence number (meaning depends on the kind, below)
    6       4      echo: RESYNC frames only, the nonce of the RESYNC_REQUEST answered
    ...     L      payload: DATA and RESYNC frames only (L >= 0), the scheme's bytes
    ...     t      tag: present iff bit 7 of kind; HMAC-SHA256(key, context || every byte
                   before the tag) truncated to its first t = tag_bits / 8 bytes; the
                   context, never sent, is the run's session id and the kind's direction
                   (FrameKey.tag)
    end-4   4      CRC-32 (zlib.crc32) of every byte before it, tag included

The kinds (:class:`FrameKind`) and the meaning of ``seq``:

* ``DATA`` (sensor → controller): ``seq`` is the sensor's sequence number. It increases by
  one per new packet; a retransmission repeats the ``seq`` of the packet it repeats, so the
  receiver's :class:`ReplayWindow` drops whichever copy arrives second.
* ``ACK`` (controller → sensor): ``seq`` is the sequence number of the DATA or RESYNC frame
  acknowledged; no payload.
* ``ACK_AT`` (controller → sensor, the recovery protocol): ``seq`` as for ACK; the payload
  is the 16-bit reception slot at which the frame was decoded
  (:mod:`bitrate_etc.network.recovery`).
* ``RESYNC_REQUEST`` (controller → sensor): sent by a controller that has no decoder state
  (a restart). ``seq`` is a fresh random nonce; no payload.
* ``RESYNC`` (sensor → controller): ``seq`` continues the sensor's sequence numbers,
  ``echo`` repeats the nonce of the request it answers, and the payload is the scheme's
  resynchronising packet. A restarted controller accepts only the RESYNC that echoes its
  own nonce, so a recorded RESYNC of an earlier run replayed to it is refused even though
  its replay window starts empty.

Sequence numbers are 32 bits and do not wrap: :func:`encode_frame` refuses ``seq`` outside
``[0, 2**32 - 1]``. At 100 frames per second the space lasts 497 days; a session that
needs more starts again with a new key.

Checks in :func:`decode_frame`, in this order, each with its own error
(:mod:`bitrate_etc.network.errors`): length at least the 10 bytes of the smallest frame
(:class:`FrameTruncated`), CRC-32 (:class:`FrameCRCError`), version
(:class:`FrameVersionError`), kind byte (:class:`FrameMalformed`), tag present iff a key is
configured (:class:`FrameAuthError`), length for the kind and tag (:class:`FrameTruncated`),
tag (:class:`FrameAuthError`), no payload on ACK and RESYNC_REQUEST
(:class:`FrameMalformed`). The CRC comes first because it tells channel noise from a forgery:
CRC-32 detects every error burst of at most 32 bits (its generator has degree 32 and a
non-zero constant term), single-bit flips included, while anyone can compute a CRC, so only
the tag stops a forger.

Everything here is pure: no sockets, no clocks, no global state.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
import zlib
from dataclasses import dataclass, field

from bitrate_etc.errors import InvalidExperiment
from bitrate_etc.network.errors import (
    FrameAuthError,
    FrameCRCError,
    FrameMalformed,
    FrameReplayed,
    FrameTruncated,
    FrameVersionError,
    NetworkUsageError,
)

__all__ = [
    "CRC_BITS",
    "DEFAULT_TAG_BITS",
    "DIRECTIONS",
    "FRAME_VERSION",
    "MAX_SESSION_BYTES",
    "MAX_TAG_BITS",
    "MIN_KEY_BYTES",
    "MIN_TAG_BITS",
    "SEQ_BITS",
    "SEQ_MAX",
    "Frame",
    "FrameKey",
    "FrameKind",
    "ReplayWindow",
    "decode_frame",
    "encode_frame",
    "frame_bits",
    "frame_overhead_bits",
]

#: The version byte this module writes and the only one it reads.
FRAME_VERSION = 1
#: Width of the sequence number field (and of the RESYNC echo field).
SEQ_BITS = 32
#: The largest sequence number; sequence numbers do not wrap.
SEQ_MAX = 2**SEQ_BITS - 1
#: Width of the CRC-32 trailer.
CRC_BITS = 32
#: Default authentication tag: HMAC-SHA256 truncated to 64 bits.
DEFAULT_TAG_BITS = 64
#: Bounds on the tag length, in bits (whole bytes only). A forger passes a t-bit tag with
#: probability 2**-t per attempt; SHA-256 gives at most 256 bits.
MIN_TAG_BITS = 32
MAX_TAG_BITS = 256
#: A pre-shared key has at least this many bytes (128 bits).
MIN_KEY_BYTES = 16

_TAGGED = 0x80
_KIND_MASK = 0x0F
_RESERVED = 0x70
_HEAD = struct.Struct(">BBI")  # version, kind byte, seq
_ECHO = struct.Struct(">I")
_CRC = struct.Struct(">I")
_MIN_FRAME_BYTES = _HEAD.size + _CRC.size  # an untagged ACK or RESYNC_REQUEST


class FrameKind(enum.IntEnum):
    """The kind code in bits 0-3 of the frame's second byte."""

    #: Sensor → controller: a scheme packet. ``seq``: the sensor's sequence number.
    DATA = 1
    #: Controller → sensor: ``seq`` is the acknowledged sequence number. No payload.
    ACK = 2
    #: Controller → sensor, from a controller without decoder state. ``seq``: a fresh nonce.
    RESYNC_REQUEST = 3
    #: Sensor → controller: a resynchronising packet; ``echo`` is the request's nonce.
    RESYNC = 4
    #: Controller → sensor (the recovery protocol, :mod:`bitrate_etc.network.recovery`):
    #: ``seq`` is the acknowledged sequence number; the payload is the 16-bit reception
    #: slot m at which the frame was decoded.
    ACK_AT = 5


_WITH_PAYLOAD = frozenset({FrameKind.DATA, FrameKind.RESYNC, FrameKind.ACK_AT})


def _check_u32(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise NetworkUsageError(
            f"`{name}` = {value!r} is not an integer: it is a {SEQ_BITS}-bit unsigned field",
            parameter=name,
        )
    if not 0 <= value <= SEQ_MAX:
        raise NetworkUsageError(
            f"`{name}` = {value} does not fit the {SEQ_BITS}-bit field: it must lie in "
            f"[0, {SEQ_MAX}] (sequence numbers do not wrap)",
            parameter=name,
        )
    return value


@dataclass(frozen=True)
class Frame:
    """One frame, decoded: its kind, sequence number, RESYNC echo and payload.

    Parameters
    ----------
    kind : FrameKind
        What the frame is (module docstring, "The kinds").
    seq : int
        The 32-bit sequence number field; its meaning depends on ``kind``.
    payload : bytes
        The scheme's bytes, opaque here; only DATA and RESYNC frames carry one.
    echo : int or None
        RESYNC only (and required there): the nonce of the RESYNC_REQUEST answered.

    Raises
    ------
    NetworkUsageError
        A ``ValueError``: a field out of its range (a sensor that ran out of sequence
        numbers), a payload on a kind without one, ``echo`` missing on a RESYNC or present
        on another kind.
    """

    kind: FrameKind
    seq: int
    payload: bytes = b""
    echo: int | None = None

    def __post_init__(self) -> None:
        try:
            kind = FrameKind(self.kind)
        except ValueError as exc:
            raise NetworkUsageError(
                f"`kind` = {self.kind!r} is not a frame kind: it must be one of "
                f"{[int(k) for k in FrameKind]}",
                parameter="kind",
            ) from exc
        object.__setattr__(self, "kind", kind)
        _check_u32("seq", self.seq)
        if not isinstance(self.payload, bytes | bytearray | memoryview):
            raise NetworkUsageError(
                f"`payload` is a {type(self.payload).__name__}: it must be bytes",
                parameter="payload",
            )
        object.__setattr__(self, "payload", bytes(self.payload))
        if self.payload and kind not in _WITH_PAYLOAD:
            raise NetworkUsageError(
                f"`payload` has {len(self.payload)} bytes but a {kind.name} frame carries "
                "none (only DATA and RESYNC frames have a payload)",
                parameter="payload",
            )
        if kind is FrameKind.RESYNC:
            if self.echo is None:
                raise NetworkUsageError(
                    "`echo` is missing: a RESYNC frame repeats the nonce of the "
                    "RESYNC_REQUEST it answers",
                    parameter="echo",
                )
            _check_u32("echo", self.echo)
        elif self.echo is not None:
            raise NetworkUsageError(
                f"`echo` = {self.echo!r} on a {kind.name} frame: only RESYNC frames have "
                "an echo field",
                parameter="echo",
            )

    @classmethod
    def data(cls, seq: int, payload: bytes) -> Frame:
        """A DATA frame: the scheme's ``payload`` with the sensor's sequence number."""
        return cls(FrameKind.DATA, seq, payload)

    @classmethod
    def ack(cls, seq: int) -> Frame:
        """An ACK of the DATA or RESYNC frame numbered ``seq``."""
        return cls(FrameKind.ACK, seq)

    @classmethod
    def ack_at(cls, seq: int, slot: int) -> Frame:
        """An ACK of frame ``seq`` decoded at reception slot ``slot`` (16 bits)."""
        if not (isinstance(slot, int) and 0 <= slot < 1 << 16):
            raise NetworkUsageError(
                f"`slot` = {slot!r} must be an integer in [0, 65535] (16 bits)",
                parameter="slot",
            )
        return cls(FrameKind.ACK_AT, seq, slot.to_bytes(2, "big"))

    @classmethod
    def resync_request(cls, nonce: int) -> Frame:
        """A RESYNC_REQUEST from a controller without decoder state, with a fresh ``nonce``."""
        return cls(FrameKind.RESYNC_REQUEST, nonce)

    @classmethod
    def resync(cls, seq: int, echo: int, payload: bytes) -> Frame:
        """A RESYNC frame answering the request whose nonce is ``echo``."""
        return cls(FrameKind.RESYNC, seq, payload, echo)


@dataclass(frozen=True)
class FrameKey:
    """A pre-shared key and the length of the truncated HMAC-SHA256 tag.

    Parameters
    ----------
    key : bytes
        At least ``MIN_KEY_BYTES`` = 16 bytes; never shown in ``repr``.
    tag_bits : int
        Whole bytes in ``[MIN_TAG_BITS, MAX_TAG_BITS]`` = [32, 256]; default 64. A forged
        frame passes with probability ``2**-tag_bits`` per attempt. Every frame then costs
        ``tag_bits`` more bits (:func:`frame_overhead_bits`), the price of authentication
        reported beside the unauthenticated rate.

    Raises
    ------
    InvalidExperiment
        A ``ValueError``: a key too short or a tag length out of range.
    """

    key: bytes = field(repr=False)
    tag_bits: int = DEFAULT_TAG_BITS
    session: bytes = b""

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes | bytearray):
            raise InvalidExperiment(
                f"`key` is a {type(self.key).__name__}: a pre-shared key is bytes",
                parameter="key",
            )
        object.__setattr__(self, "key", bytes(self.key))
        if len(self.key) < MIN_KEY_BYTES:
            raise InvalidExperiment(
                f"`key` has {len(self.key)} bytes: a pre-shared key needs at least "
                f"{MIN_KEY_BYTES} ({8 * MIN_KEY_BYTES} bits)",
                parameter="key",
            )
        _check_tag_bits(self.tag_bits)
        if not isinstance(self.session, bytes | bytearray) or len(self.session) > MAX_SESSION_BYTES:
            raise InvalidExperiment(
                f"`session` must be bytes of at most {MAX_SESSION_BYTES}: the run's random id "
                "(`secrets.token_bytes(16)`)",
                parameter="session",
            )
        object.__setattr__(self, "session", bytes(self.session))

    @property
    def tag_bytes(self) -> int:
        """The tag's length in bytes."""
        return self.tag_bits // 8

    def with_session(self, session: bytes) -> FrameKey:
        """This key bound to the run ``session`` (its tags verify in that run only)."""
        return FrameKey(self.key, self.tag_bits, session)

    def tag(self, message: bytes) -> bytes:
        """HMAC-SHA256(key, context || message) truncated to its first ``tag_bytes`` bytes.

        The context, never sent, is the run's session id and the direction of the frame's
        kind (:data:`DIRECTIONS`, read from ``message[1]``): a frame recorded in another run,
        or one of the other direction, does not verify."""
        return hmac.new(
            self.key, _tag_context(self.session, message) + message, hashlib.sha256
        ).digest()[: self.tag_bytes]


#: The direction of each kind, bound into its tag (:meth:`FrameKey.tag`).
DIRECTIONS = {
    FrameKind.DATA: b"sensor>controller",
    FrameKind.RESYNC: b"sensor>controller",
    FrameKind.ACK: b"controller>sensor",
    FrameKind.ACK_AT: b"controller>sensor",
    FrameKind.RESYNC_REQUEST: b"controller>sensor",
}
#: A session id has at most this many bytes (the runtime draws 16).
MAX_SESSION_BYTES = 64


def _tag_context(session: bytes, message: bytes) -> bytes:
    code = message[1] & _KIND_MASK if len(message) > 1 else 0
    direction = (
        DIRECTIONS.get(FrameKind(code), b"") if code in FrameKind._value2member_map_ else b""
    )
    return b"bitrate-etc frame 1\x00" + bytes([len(session)]) + session + direction + b"\x00"


def _check_tag_bits(tag_bits: object) -> int:
    if (
        isinstance(tag_bits, bool)
        or not isinstance(tag_bits, int)
        or tag_bits % 8
        or not MIN_TAG_BITS <= tag_bits <= MAX_TAG_BITS
    ):
        raise InvalidExperiment(
            f"`tag_bits` = {tag_bits!r} is not a tag length: it must be a multiple of 8 in "
            f"[{MIN_TAG_BITS}, {MAX_TAG_BITS}] (HMAC-SHA256 truncated to whole bytes)",
            parameter="tag_bits",
        )
    return tag_bits


def frame_overhead_bits(kind: FrameKind = FrameKind.DATA, *, tag_bits: int = 0) -> int:
    """Header and trailer bits of one frame: every bit but the payload's.

    Parameters
    ----------
    kind : FrameKind
        RESYNC frames carry the 32-bit echo field besides the common header.
    tag_bits : int
        0 for an unauthenticated frame, else the tag length (:class:`FrameKey`).

    Returns
    -------
    int
        8 (version) + 8 (kind) + 32 (seq) [+ 32 (echo, RESYNC)] + tag_bits + 32 (CRC-32):
        80 bits for DATA, ACK and RESYNC_REQUEST without a tag, 144 with the default 64-bit
        tag; 112 and 176 for RESYNC. These are the bits the rates count on top of the
        scheme's packet (its header bits are counted in the rates); the UDP and IP
        headers of a real link are not counted.
    """
    try:
        kind = FrameKind(kind)
    except ValueError as exc:
        raise NetworkUsageError(
            f"`kind` = {kind!r} is not a frame kind: it must be one of "
            f"{[int(k) for k in FrameKind]}",
            parameter="kind",
        ) from exc
    if tag_bits != 0:
        _check_tag_bits(tag_bits)
    echo = SEQ_BITS if kind is FrameKind.RESYNC else 0
    return 8 * _HEAD.size + echo + tag_bits + CRC_BITS


def frame_bits(frame: Frame, *, tag_bits: int = 0) -> int:
    """Every bit of ``frame`` on the wire: :func:`frame_overhead_bits` plus its payload's."""
    return frame_overhead_bits(frame.kind, tag_bits=tag_bits) + 8 * len(frame.payload)


def encode_frame(frame: Frame, *, key: FrameKey | None = None) -> bytes:
    """The bytes of ``frame`` (layout in the module docstring), tagged when ``key`` is given.

    Parameters
    ----------
    frame : Frame
        The frame to write (validated when it was built).
    key : FrameKey or None
        With a key, bit 7 of the kind byte is set and the truncated HMAC-SHA256 tag of every
        byte before it follows the payload.

    Returns
    -------
    bytes
        ``frame_bits(frame, tag_bits=...) // 8`` bytes, ending with the CRC-32.
    """
    kind_byte = int(frame.kind) | (_TAGGED if key is not None else 0)
    out = bytearray(_HEAD.pack(FRAME_VERSION, kind_byte, frame.seq))
    if frame.kind is FrameKind.RESYNC:
        assert frame.echo is not None  # Frame.__post_init__ requires it
        out += _ECHO.pack(frame.echo)
    out += frame.payload
    if key is not None:
        out += key.tag(bytes(out))
    out += _CRC.pack(zlib.crc32(out))
    return bytes(out)


def decode_frame(data: bytes, *, key: FrameKey | None = None) -> Frame:
    """Parse and check one datagram (checks and their order in the module docstring).

    Parameters
    ----------
    data : bytes
        The datagram, exactly as received.
    key : FrameKey or None
        With a key, only frames with a valid tag are accepted; without one, only untagged
        frames.

    Returns
    -------
    Frame
        The frame. Its sequence number is not checked against earlier frames here: pass it
        to a :class:`ReplayWindow` after this function accepted the frame.

    Raises
    ------
    FrameTruncated, FrameCRCError, FrameVersionError, FrameMalformed, FrameAuthError
        All subclasses of :class:`~bitrate_etc.network.errors.FrameError`, itself a
        ``ValueError`` and a :class:`~bitrate_etc.errors.BitrateEtcError`.
    """
    data = bytes(data)
    body = _checked_body(data)
    kind, seq = _kind_of(body, key)
    tag_len = key.tag_bytes if key is not None else 0
    head_len = _HEAD.size + (_ECHO.size if kind is FrameKind.RESYNC else 0)
    if len(body) < head_len + tag_len:
        raise FrameTruncated(
            f"{kind.name} frame has {len(data)} bytes: it needs at least "
            f"{head_len + tag_len + 4} (header {head_len}, tag {tag_len}, CRC-32 4)",
            parameter="frame",
        )
    signed = body if key is None else _verified(body, key, kind, seq)
    echo = _ECHO.unpack_from(signed, _HEAD.size)[0] if kind is FrameKind.RESYNC else None
    payload = signed[head_len:]
    if payload and kind not in _WITH_PAYLOAD:
        raise FrameMalformed(
            f"{kind.name} frame {seq} has {len(payload)} payload bytes: it carries none",
            parameter="frame.payload",
        )
    return Frame(kind, seq, payload, echo)


def _checked_body(data: bytes) -> bytes:
    """The datagram without its CRC-32 trailer, once its length and CRC are checked."""
    n = len(data)
    if n < _MIN_FRAME_BYTES:
        raise FrameTruncated(
            f"datagram has {n} bytes: the smallest frame has {_MIN_FRAME_BYTES} (version 1 "
            f"+ kind 1 + seq 4 + CRC-32 4)",
            parameter="frame",
        )
    body, (crc,) = data[:-4], _CRC.unpack(data[-4:])
    actual = zlib.crc32(body)
    if actual != crc:
        raise FrameCRCError(
            f"CRC-32 mismatch: the trailer says 0x{crc:08x} but the {len(body)} bytes before "
            f"it give 0x{actual:08x}",
            parameter="frame.crc32",
        )
    return body


def _kind_of(body: bytes, key: FrameKey | None) -> tuple[FrameKind, int]:
    """The frame's kind and sequence number, once its version, kind byte and tag flag
    (against ``key``: a tag exactly when a key is configured) are checked."""
    version, kind_byte, seq = _HEAD.unpack_from(body)
    if version != FRAME_VERSION:
        raise FrameVersionError(
            f"frame version {version}: this code reads version {FRAME_VERSION} only",
            parameter="frame.version",
        )
    code = kind_byte & _KIND_MASK
    if kind_byte & _RESERVED or code not in FrameKind._value2member_map_:
        raise FrameMalformed(
            f"kind byte 0x{kind_byte:02x}: bits 4-6 must be zero and bits 0-3 one of "
            f"{[int(k) for k in FrameKind]}",
            parameter="frame.kind",
        )
    kind = FrameKind(code)
    tagged = bool(kind_byte & _TAGGED)
    if tagged and key is None:
        raise FrameAuthError(
            f"{kind.name} frame {seq} carries a tag (bit 7 of its kind byte) but no key is "
            "configured: the receiver cannot check it",
            parameter="frame.tag",
        )
    if key is not None and not tagged:
        raise FrameAuthError(
            f"{kind.name} frame {seq} has no tag but a key is configured: unauthenticated "
            "frames are dropped",
            parameter="frame.tag",
        )
    return kind, seq


def _verified(body: bytes, key: FrameKey, kind: FrameKind, seq: int) -> bytes:
    """The signed part of a tagged frame, once its tag is checked."""
    signed, tag = body[: -key.tag_bytes], body[-key.tag_bytes :]
    if not hmac.compare_digest(tag, key.tag(signed)):
        raise FrameAuthError(
            f"{kind.name} frame {seq}: the {key.tag_bits}-bit HMAC-SHA256 tag does not "
            "match the frame (forged, or signed with another key)",
            parameter="frame.tag",
        )
    return signed


class ReplayWindow:
    """A receiver's record of accepted sequence numbers: drops duplicates and old frames.

    The sliding window of IPsec ESP (RFC 4303, Section 3.4.3, whose default size is also
    64): the highest sequence number accepted so far, ``highest``, and a bitmap of which of
    ``highest - size + 1 .. highest`` were accepted. A number is refused when it was
    accepted before or when it is at most ``highest - size`` (too old to tell); any other
    number is accepted, so frames that arrive out of order within the window are kept.

    Feed it only frames that :func:`decode_frame` accepted (CRC, and tag when there is a
    key): a forged sequence number must not move the window. This object is state: the
    only mutable class of this module.

    Parameters
    ----------
    size : int
        Window length, at least 1. Default 64.
    """

    __slots__ = ("_bitmap", "_highest", "size")

    def __init__(self, size: int = 64) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise InvalidExperiment(
                f"`size` = {size!r} is not a window length: it must be an integer >= 1",
                parameter="size",
            )
        self.size = size
        self._highest: int | None = None
        self._bitmap = 0  # bit i: highest - i was accepted

    @property
    def highest(self) -> int | None:
        """The highest sequence number accepted, or None before the first."""
        return self._highest

    def check(self, seq: int) -> None:
        """Raise :class:`FrameReplayed` if ``seq`` would be refused; change nothing."""
        _check_u32("seq", seq)
        if self._highest is None or seq > self._highest:
            return
        offset = self._highest - seq
        if offset >= self.size:
            raise FrameReplayed(
                f"sequence number {seq} is too old: the highest accepted is {self._highest} "
                f"and the window keeps the last {self.size} ({seq} <= {self._highest} - "
                f"{self.size})",
                parameter="frame.seq",
            )
        if (self._bitmap >> offset) & 1:
            raise FrameReplayed(
                f"sequence number {seq} was accepted before (highest accepted "
                f"{self._highest}): a duplicate or a replay",
                parameter="frame.seq",
            )

    def accept(self, seq: int) -> None:
        """Check ``seq`` (:meth:`check`) and record it as accepted."""
        self.check(seq)
        mask = (1 << self.size) - 1
        if self._highest is None:
            self._highest, self._bitmap = seq, 1
        elif seq > self._highest:
            shift = seq - self._highest
            self._bitmap = ((self._bitmap << shift) | 1) & mask if shift < self.size else 1
            self._highest = seq
        else:
            self._bitmap |= 1 << (self._highest - seq)

    def seen(self, seq: int) -> bool:
        """Whether ``seq`` would be refused (accepted before, or too old)."""
        try:
            self.check(seq)
        except FrameReplayed:
            return True
        return False

    def reset(self) -> None:
        """Forget every sequence number (a receiver that lost its state)."""
        self._highest, self._bitmap = None, 0

    def __repr__(self) -> str:
        return f"ReplayWindow(size={self.size}, highest={self._highest})"
