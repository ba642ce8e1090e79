"""Asyncio UDP endpoints: send and receive datagrams, with a timeout; nothing more.

The transport: asyncio UDP datagrams on any host and port. An endpoint is bound
to a local host and port (IPv4 or IPv6, port 0 for one the system picks), sends bytes to an
address and receives ``(bytes, address)`` pairs in arrival order. It knows nothing of frames,
clocks or control: the protocol cores (sans-I/O) are fed what it receives.

Addresses are ``(host, port)`` pairs; for IPv6 the flow info and scope id of the socket
address are dropped.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from bitrate_etc.errors import InvalidExperiment
from bitrate_etc.network.errors import NetworkUsageError, ReceiveTimeout

__all__ = [
    "MAX_DATAGRAM_BYTES",
    "MAX_SOURCES_KEPT",
    "Datagram",
    "UdpEndpoint",
    "ipv6_loopback_available",
    "open_endpoint",
]

#: The largest UDP payload per family: 65535 minus the IPv4 (20) and UDP (8) headers; for
#: IPv6, whose length field excludes its own header, 65535 minus the UDP header.
MAX_DATAGRAM_BYTES = {socket.AF_INET: 65507, socket.AF_INET6: 65527}

Address = tuple[str, int]

#: the receive buffer an endpoint asks the kernel for: datagrams that arrive while it is
#: full are dropped by the kernel, before the endpoint can count them
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024

#: an endpoint keeps the counts of this many refused source addresses (and one total)
MAX_SOURCES_KEPT = 16


@dataclass(frozen=True)
class Datagram:
    """A received datagram: its bytes, the sender's address, and the arrival time on the
    event loop's clock (``loop.time()``, real seconds)."""

    data: bytes
    addr: Address
    received_at: float


def _addr(sockaddr: Any) -> Address:
    return (str(sockaddr[0]), int(sockaddr[1]))


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, endpoint: UdpEndpoint) -> None:
        self._endpoint = endpoint

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self._endpoint._received(data, _addr(addr))

    def error_received(self, exc: Exception) -> None:
        self._endpoint.errors += 1
        if len(self._endpoint.error_samples) < MAX_SOURCES_KEPT:
            self._endpoint.error_samples.append(f"{type(exc).__name__}: {exc}")

    def connection_lost(self, exc: Exception | None) -> None:
        self._endpoint._lost()


class UdpEndpoint:
    """A bound UDP socket on the running event loop; build it with :func:`open_endpoint`.

    Received datagrams wait in a queue of at most ``max_queue``; when it is full, an arriving
    datagram is dropped and counted in :attr:`dropped` (as a full socket buffer would drop
    it). Errors the system reports on the socket (an ICMP port unreachable after a send, for
    instance) are counted in :attr:`errors` (the first few kept in :attr:`error_samples`),
    not raised. With :attr:`allow` set, a datagram from any other address is dropped before
    it is queued and counted in :attr:`refused_sources` (by address, the first
    :data:`MAX_SOURCES_KEPT`; the rest in :attr:`refused_other`): a flood from a third party
    costs the receiver a callback, never a place in the queue.
    """

    def __init__(self, max_queue: int) -> None:
        self._transport: asyncio.DatagramTransport | None = None
        self._queue: asyncio.Queue[Datagram | None] = asyncio.Queue()
        self._max_queue = max_queue
        self._loop = asyncio.get_running_loop()
        self.family = socket.AF_INET
        self.dropped = 0
        self.errors = 0
        self.error_samples: list[str] = []
        #: the addresses heard (None: every address)
        self.allow: set[Address] | None = None
        self.refused_sources: dict[str, int] = {}
        self.refused_other = 0
        self._closed = False

    # callbacks of _Protocol
    def _received(self, data: bytes, addr: Address) -> None:
        if self.allow is not None and addr not in self.allow:
            name = f"{addr[0]}:{addr[1]}"
            if name in self.refused_sources or len(self.refused_sources) < MAX_SOURCES_KEPT:
                self.refused_sources[name] = self.refused_sources.get(name, 0) + 1
            else:
                self.refused_other += 1
            return
        if self._queue.qsize() >= self._max_queue:
            self.dropped += 1
            return
        self._queue.put_nowait(Datagram(bytes(data), addr, self._loop.time()))

    def _lost(self) -> None:
        self._closed = True
        self._queue.put_nowait(None)  # wakes a pending recv

    @property
    def local_address(self) -> Address:
        """The bound ``(host, port)``; the port is the real one when 0 was asked."""
        assert self._transport is not None
        return _addr(self._transport.get_extra_info("sockname"))

    @property
    def closed(self) -> bool:
        return self._closed

    def send(self, data: bytes, addr: Address) -> None:
        """Send ``data`` as one datagram to ``addr`` = ``(host, port)``.

        Raises
        ------
        NetworkUsageError
            A ``ValueError``: the endpoint is closed, or ``data`` exceeds the largest UDP
            payload of the endpoint's family (:data:`MAX_DATAGRAM_BYTES`).
        """
        if self._closed or self._transport is None:
            raise NetworkUsageError("send on a closed UDP endpoint", parameter="endpoint")
        limit = MAX_DATAGRAM_BYTES[self.family]
        if len(data) > limit:
            raise NetworkUsageError(
                f"datagram of {len(data)} bytes: a UDP payload over "
                f"{'IPv6' if self.family == socket.AF_INET6 else 'IPv4'} has at most "
                f"{limit} bytes",
                parameter="data",
            )
        self._transport.sendto(bytes(data), addr)

    async def recv(self, timeout: float | None = None) -> Datagram:
        """The next datagram, waiting at most ``timeout`` real seconds (None: forever).

        Raises
        ------
        ReceiveTimeout
            A ``TimeoutError``: nothing arrived within ``timeout`` seconds.
        NetworkUsageError
            The endpoint is closed and its queue is empty.
        """
        if timeout is not None and not timeout >= 0:
            raise NetworkUsageError(
                f"`timeout` = {timeout!r} must be >= 0 seconds or None", parameter="timeout"
            )
        if self._closed and self._queue.empty():
            raise NetworkUsageError("recv on a closed UDP endpoint", parameter="endpoint")
        try:
            item = await asyncio.wait_for(self._queue.get(), timeout)
        except TimeoutError as exc:
            raise ReceiveTimeout(
                f"no datagram on {self.local_address} within `timeout` = {timeout!r} s",
                parameter="timeout",
            ) from exc
        if item is None:
            raise NetworkUsageError(
                "the UDP endpoint was closed while waiting", parameter="endpoint"
            )
        return item

    def pending(self) -> int:
        """How many received datagrams wait in the queue."""
        return self._queue.qsize()

    def close(self) -> None:
        """Close the socket (idempotent); a pending :meth:`recv` raises."""
        if self._transport is not None and not self._transport.is_closing():
            self._transport.close()

    async def __aenter__(self) -> UdpEndpoint:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
        await asyncio.sleep(0)  # let connection_lost run


async def open_endpoint(
    host: str = "127.0.0.1", port: int = 0, *, max_queue: int = 1024
) -> UdpEndpoint:
    """Bind a UDP endpoint on ``host``:``port`` on the running event loop.

    Parameters
    ----------
    host : str
        A local address or name: ``"127.0.0.1"``, ``"::1"``, ``"0.0.0.0"``, ``"::"``; its
        family (IPv4 or IPv6) is the endpoint's.
    port : int
        In [0, 65535]; 0 lets the system pick (read it from
        :attr:`UdpEndpoint.local_address`).
    max_queue : int
        At most this many received datagrams wait (>= 1).

    Returns
    -------
    UdpEndpoint
        Use it as ``async with await open_endpoint(...) as ep:`` or close it.
    """
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InvalidExperiment(
            f"`port` = {port!r} is not a UDP port: it must be an integer in [0, 65535]",
            parameter="port",
        )
    if isinstance(max_queue, bool) or not isinstance(max_queue, int) or max_queue < 1:
        raise InvalidExperiment(
            f"`max_queue` = {max_queue!r} must be an integer >= 1", parameter="max_queue"
        )
    loop = asyncio.get_running_loop()
    endpoint = UdpEndpoint(max_queue)
    transport, _ = await loop.create_datagram_endpoint(
        lambda: _Protocol(endpoint), local_addr=(host, port)
    )
    endpoint._transport = transport
    sock = transport.get_extra_info("socket")
    if sock is not None:  # room for bursts (the kernel caps it at net.core.rmem_max)
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
    endpoint.family = sock.family if sock is not None else socket.AF_INET
    return endpoint


def ipv6_loopback_available() -> bool:
    """Whether a UDP socket can bind ``::1`` here (IPv6 may be disabled in containers)."""
    if not socket.has_ipv6:
        return False
    with contextlib.suppress(OSError), socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
        s.bind(("::1", 0))
        return True
    return False
