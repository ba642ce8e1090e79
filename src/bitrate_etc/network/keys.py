"""The pre-shared key file of a networked run, and the run's session id.

A key file holds the key as text: 64 hexadecimal digits (32 random bytes), written by
:func:`new_key` (``bitrate-etc key new FILE``) with mode 0600. :func:`load_key` refuses a
missing file, one that the group or others can read, and a key shorter than
:data:`~bitrate_etc.network.frame.MIN_KEY_BYTES`, each with the fix. Every process of a run
loads the same file: the key authenticates the frames
(:class:`~bitrate_etc.network.frame.FrameKey`) and the processes' own messages
(:mod:`bitrate_etc.network.link`).

The session id is 16 random bytes drawn once per run (:func:`new_session`) and given to
every process (``--session HEX``); every tag covers it, so nothing recorded in one run
verifies in another.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from .errors import KeyFileError
from .frame import DEFAULT_TAG_BITS, MIN_KEY_BYTES, FrameKey

__all__ = ["KEY_BYTES", "SESSION_BYTES", "load_key", "new_key", "new_session", "parse_session"]

#: a new key's length (256 bits)
KEY_BYTES = 32
#: a session id's length (128 bits)
SESSION_BYTES = 16


def new_key(path: str | Path) -> Path:
    """Write a fresh random key to ``path`` (mode 0600; an existing file is refused)."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(
            f"`FILE` = {str(p)!r} exists: a key is never overwritten (remove it first, or "
            "choose another name)",
            parameter="FILE",
        ) from None
    except OSError as exc:
        raise KeyFileError(
            f"`FILE` = {str(p)!r} cannot be created: {exc.strerror}", parameter="FILE"
        ) from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(secrets.token_hex(KEY_BYTES) + "\n")
    os.chmod(p, 0o600)  # whatever the umask
    return p


def load_key(path: str | Path, *, tag_bits: int = DEFAULT_TAG_BITS) -> FrameKey:
    """The key of the file ``path`` (hexadecimal text, or raw bytes of an older file).

    Raises
    ------
    KeyFileError
        A ``ValueError``: the file is missing or unreadable, the group or others may read it
        (the fix: ``chmod 600``), or the key is shorter than 16 bytes.
    """
    p = Path(path)
    try:
        mode = p.stat().st_mode
        raw = p.read_bytes()
    except FileNotFoundError:
        raise KeyFileError(
            f"`--key-file` = {str(p)!r} does not exist: make one with `bitrate-etc key new "
            f"{p}` and give the same file to every process",
            parameter="--key-file",
        ) from None
    except OSError as exc:
        raise KeyFileError(
            f"`--key-file` = {str(p)!r} cannot be read: {exc.strerror}", parameter="--key-file"
        ) from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise KeyFileError(
            f"`--key-file` = {str(p)!r} has mode {stat.S_IMODE(mode):04o}: the group or others "
            f"may read the key; a pre-shared key must be private (fix: `chmod 600 {p}`)",
            parameter="--key-file",
        )
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = text
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(
            f"`--key-file` = {str(p)!r} holds {len(key)} key bytes: a pre-shared key needs at "
            f"least {MIN_KEY_BYTES} (make one with `bitrate-etc key new FILE`)",
            parameter="--key-file",
        )
    return FrameKey(key, tag_bits)


def new_session() -> bytes:
    """A fresh run's session id (:data:`SESSION_BYTES` random bytes)."""
    return secrets.token_bytes(SESSION_BYTES)


def parse_session(text: str) -> bytes:
    """The session id of ``--session HEX`` (at least 8 bytes)."""
    try:
        session = bytes.fromhex(text)
    except ValueError:
        session = b""
    if not 8 <= len(session) <= 64:
        raise KeyFileError(
            f"`--session` = {text!r} must be 16 to 128 hexadecimal digits, the same for every "
            "process of the run (draw one per run: `bitrate-etc key session`)",
            parameter="--session",
        )
    return session
