"""The exceptions of the network runtime.

They follow :mod:`bitrate_etc.errors`: every class derives from
:class:`~bitrate_etc.errors.BitrateEtcError` and from the built-in exception a caller would
naturally catch, so ``except ValueError`` catches every rejected frame and ``except
TimeoutError`` a receive that timed out.

* :class:`FrameError` (``ValueError``) is the base of every rejected frame. A receiver drops
  and logs such a frame, it never decodes it (faults are handled, not ignored, and
  "Nobody else in the loop"). Its subclasses say why: :class:`FrameTruncated`,
  :class:`FrameCRCError`, :class:`FrameVersionError`, :class:`FrameMalformed`,
  :class:`FrameAuthError`, :class:`FrameReplayed`.
* :class:`NetworkUsageError` (``ValueError``): a call that breaks the rules of an API of this
  package (a frame built with a field out of range, a clock moved backwards, a frame
  submitted to the emulator before the previous one).
* :class:`ReceiveTimeout` (``TimeoutError``): no datagram arrived within the timeout.
"""

from __future__ import annotations

from bitrate_etc.errors import BitrateEtcError

__all__ = [
    "FrameAuthError",
    "FrameCRCError",
    "FrameError",
    "FrameExpired",
    "FrameMalformed",
    "FrameReplayed",
    "FrameStale",
    "FrameTruncated",
    "FrameVersionError",
    "KeyFileError",
    "MessageRefused",
    "NetworkError",
    "NetworkUsageError",
    "PeerSilent",
    "ReceiveTimeout",
]


class NetworkError(BitrateEtcError):
    """Base class of every error raised on purpose by :mod:`bitrate_etc.network`."""


class FrameError(NetworkError, ValueError):
    """A datagram that is not a valid frame; the receiver drops it and never decodes it."""


class FrameTruncated(FrameError):
    """The datagram is shorter than the smallest frame of its kind."""


class FrameCRCError(FrameError):
    """The CRC-32 in the trailer does not match the bytes before it (a corrupted frame)."""


class FrameVersionError(FrameError):
    """The CRC is good but the version byte names a frame format this code does not read."""


class FrameMalformed(FrameError):
    """The CRC and version are good but a field breaks the format (unknown kind, ...)."""


class FrameAuthError(FrameError):
    """The authentication tag is wrong, missing where a key is configured, or unexpected."""


class FrameReplayed(FrameError):
    """The sequence number was accepted before, or is older than the replay window."""


class FrameStale(FrameError):
    """A valid frame that is not the one the receiver waits for (an ACK of another frame, a
    RESYNC that does not echo the receiver's nonce, a DATA frame to a controller without
    state)."""


class FrameExpired(FrameError):
    """A valid frame arriving after its sender gave up on it (recovery protocol: its slot
    falls after t_k + expiry, or after the horizon)."""


class NetworkUsageError(NetworkError, ValueError):
    """A call broke an API rule of the network runtime (e.g. time moved backwards)."""


class ReceiveTimeout(NetworkError, TimeoutError):
    """No datagram arrived within the timeout."""


class KeyFileError(NetworkError, ValueError):
    """A key file that is missing, readable by others, or too short; a bad session id."""


class MessageRefused(NetworkError, ValueError):
    """A process's message (:mod:`bitrate_etc.network.link`) refused: its tag, its session,
    its sender or receiver, its sequence number or its encoding is wrong. ``reason`` is the
    short name the reports count it under."""

    def __init__(self, message: str, *, reason: str, parameter: str = "message") -> None:
        super().__init__(message, parameter=parameter)
        self.reason = reason


class PeerSilent(NetworkError, TimeoutError):
    """A process waited longer than its timeout for a peer's message (a peer died, or the
    link is flooded): the run ends and the report names it."""
