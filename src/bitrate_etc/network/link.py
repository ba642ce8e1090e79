"""The processes' own messages (plant <-> sensor, controller -> plant, the commands), sealed.

A message is a JSON object of plain values (the node converts numpy arrays with
:func:`~bitrate_etc.network.runtime.to_plain`; floats round-trip exactly) that names
its ``op``, its ``sender`` and receiver (``to``) roles, its sequence number ``n`` on that
link (one counter per receiver) and, without a key, the run's session id (``s``).
With a key the datagram is the JSON text, a zero byte and a 32-byte tag::

    tag = HMAC-SHA256(K_link, "bitrate-etc link 1" || 0 || len(session) || session || json)
    K_link = HMAC-SHA256(key, "bitrate-etc link key")

so the tag covers the session, the sender, the receiver (both in the JSON) and the
sequence number. :meth:`Link.open` refuses, each with its :class:`MessageRefused` reason: a
missing or wrong tag (``tag``), text that is not such an object (``malformed``), another
session (``session``), a sender that is not a configured peer or a datagram from another
address than the peer's (``sender``), another receiver (``receiver``), and a sequence
number seen before or too old (``replayed``; a process numbers its messages from its start
time in microseconds, so a restarted one continues above its predecessor). Without a
key the same checks run but anyone who can send from a peer's address can forge a message:
the runtime warns.

The link is sans-I/O: it seals bytes and opens bytes; :class:`~bitrate_etc.network.node.Node`
sends and receives them.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import time
from typing import Any

from .errors import MessageRefused
from .frame import FrameKey
from .udp import Address

__all__ = ["LINK_TAG_BYTES", "WINDOW", "Link"]

#: a message's tag: HMAC-SHA256, untruncated (the local links are not rate-limited)
LINK_TAG_BYTES = 32
_CONTEXT = b"bitrate-etc link 1\x00"
#: a receiver remembers this many sequence numbers below the highest of each sender
WINDOW = 1024


class _Window:
    """The sequence numbers of one sender read so far: the highest, and those of the last
    :data:`WINDOW` below it (the frames' :class:`~bitrate_etc.network.frame.ReplayWindow`
    over unbounded integers: a restarted sender starts far above)."""

    def __init__(self) -> None:
        self.highest = 0
        self.seen: set[int] = set()

    def accept(self, n: int) -> bool:
        if n <= self.highest - WINDOW or n in self.seen:
            return False
        self.seen.add(n)
        self.highest = max(self.highest, n)
        if len(self.seen) > 2 * WINDOW:  # forget what the window no longer reaches
            self.seen = {m for m in self.seen if m > self.highest - WINDOW}
        return True


class Link:
    """One process's end of its message links: seals what it sends, opens what it reads.

    Parameters
    ----------
    role : this process's role (the receiver every message to it must name).
    peers : role -> address of the configured peers; only they are heard.
    session : the run's session id.
    key : the pre-shared key (its ``key`` bytes; None: unauthenticated messages).
    """

    def __init__(
        self, role: str, peers: dict[str, Address], session: bytes, key: FrameKey | None
    ) -> None:
        self.role = role
        self.peers = dict(peers)
        self.session = bytes(session)
        self._key = (
            None
            if key is None
            else hmac.new(key.key, b"bitrate-etc link key", hashlib.sha256).digest()
        )
        # a process's numbers start at its start time in microseconds, so that a restarted
        # process (the controller) continues above its predecessor's: one message per
        # microsecond is more than any process sends
        self._first = time.time_ns() // 1000
        self._sent: dict[str, int] = {}
        self._windows: dict[str, _Window] = {}

    @property
    def authenticated(self) -> bool:
        return self._key is not None

    def _tag(self, body: bytes) -> bytes:
        assert self._key is not None
        msg = _CONTEXT + bytes([len(self.session)]) + self.session + body
        return hmac.new(self._key, msg, hashlib.sha256).digest()

    def seal(self, to: str, op: str, fields: dict[str, Any]) -> bytes:
        """The datagram of message ``op`` with ``fields`` (plain JSON values) to the peer
        ``to``."""
        n = self._sent.get(to, self._first) + 1
        self._sent[to] = n
        head: dict[str, Any] = {"op": op, "sender": self.role, "to": to, "n": n}
        if self._key is None:
            head["s"] = self.session.hex()
        body = json.dumps({**head, **fields}, allow_nan=True).encode()
        return body if self._key is None else body + b"\x00" + self._tag(body)

    def open(self, data: bytes, addr: Address) -> dict[str, Any]:
        """The message of ``data`` received from ``addr``, checked (module docstring).

        Raises
        ------
        MessageRefused
            With its ``reason``; nothing is changed by a refused message.
        """
        data = bytes(data)
        if self._key is not None:
            body, sep, tag = data.partition(b"\x00")
            if not sep or len(tag) != LINK_TAG_BYTES:
                raise MessageRefused("a message without its tag", reason="tag")
            if not hmac.compare_digest(tag, self._tag(body)):
                raise MessageRefused(
                    "a message whose HMAC-SHA256 tag does not match (forged, another key, "
                    "or another run)",
                    reason="tag",
                )
        else:
            body = data
        try:
            msg = json.loads(body.decode())
        except (UnicodeDecodeError, ValueError):
            raise MessageRefused("not a JSON message", reason="malformed") from None
        if not (
            isinstance(msg, dict)
            and isinstance(msg.get("op"), str)
            and isinstance(msg.get("sender"), str)
            and isinstance(msg.get("to"), str)
            and isinstance(msg.get("n"), int)
            and not isinstance(msg.get("n"), bool)
            and 1 <= msg["n"] < 2**63
        ):
            raise MessageRefused(
                "a message is a JSON object with `op`, `sender`, `to` and `n`", reason="malformed"
            )
        if self._key is None and msg.get("s") != self.session.hex():
            raise MessageRefused("a message of another run (session id)", reason="session")
        sender = msg["sender"]
        if sender not in self.peers or self.peers[sender] != addr:
            raise MessageRefused(
                f"a message claiming sender {sender!r} from {addr}: not a configured peer's "
                "address",
                reason="sender",
            )
        if msg["to"] != self.role:
            raise MessageRefused(
                f"a message to {msg['to']!r}, not to the {self.role}", reason="receiver"
            )
        if not self._windows.setdefault(sender, _Window()).accept(msg["n"]):
            raise MessageRefused(
                f"message {msg['n']} of the {sender} was read before, or is older than the "
                f"last {WINDOW} (a replay)",
                reason="replayed",
            )
        out: dict[str, Any] = msg
        return out
