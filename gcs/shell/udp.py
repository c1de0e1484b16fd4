"""UDP endpoints named by pymavlink/MAVProxy connection strings, as thin asyncio shells.

``udpin:HOST:PORT`` (or ``udp:``) binds and listens; it answers whoever sent to it last.
``udpout:HOST:PORT`` sends to HOST:PORT from an ephemeral port and listens there for
replies. Port 0 with ``udpin`` lets the OS choose; :attr:`UdpEndpoint.local_address` tells.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from gcs.errors import UsageError

Address = tuple[str, int]


@dataclass(frozen=True)
class ConnectionSpec:
    mode: str  # "udpin" or "udpout"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.mode}:{self.host}:{self.port}"


def parse_connection(text: str, option: str = "connection") -> ConnectionSpec:
    """Parse ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` / ``udpout:HOST:PORT``."""
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udp", "udpout"):
        raise UsageError(f"{option}: expected udpin:HOST:PORT or udpout:HOST:PORT, got {text!r}")
    mode = "udpout" if parts[0] == "udpout" else "udpin"
    host = parts[1] or "127.0.0.1"
    try:
        port = int(parts[2])
    except ValueError:
        raise UsageError(f"{option}: port must be a number, got {parts[2]!r}") from None
    if not 0 <= port <= 65535 or (mode == "udpout" and port == 0):
        raise UsageError(f"{option}: port {port} out of range")
    return ConnectionSpec(mode, host, port)


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


OnDatagram = Callable[[bytes, Address, float], None]

#: Linux socket options for kernel receive timestamps (not named in Python's socket module).
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")


class UdpEndpoint:
    """One non-blocking UDP socket on the event loop.

    Calls ``on_datagram(data, addr, arrival_s)`` for each datagram, where ``arrival_s`` is
    when the kernel received it, on the loop's clock (``loop.time()``): with the kernel's
    timestamp a busy loop does not make a packet look younger than it is.
    """

    def __init__(
        self, spec: ConnectionSpec, on_datagram: OnDatagram, learn_peer: bool = True
    ) -> None:
        """``learn_peer`` False: a ``udpin`` endpoint does not answer whoever sent last, but
        whom the caller names with :meth:`adopt_peer` (e.g. after a frame's signature was
        checked, so that forged datagrams cannot redirect our traffic)."""
        self.spec = spec
        self.on_datagram = on_datagram
        self.learn_peer = learn_peer
        self.sock: socket.socket | None = None
        self.peer: Address | None = None
        self.send_errors = 0
        self.sent = 0
        self.received = 0
        self._loop: asyncio.AbstractEventLoop | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self._loop = loop
        if self.spec.mode == "udpin":
            local: Address = (self.spec.host, self.spec.port)
        else:
            try:
                target = socket.getaddrinfo(
                    self.spec.host, self.spec.port, socket.AF_INET, socket.SOCK_DGRAM
                )[0][4]
            except OSError as exc:
                raise UsageError(
                    f"{self.spec}: cannot resolve {self.spec.host}: {exc.strerror or exc}"
                ) from None
            self.peer = (str(target[0]), int(target[1]))
            local = ("127.0.0.1" if _is_loopback(self.peer[0]) else "0.0.0.0", 0)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(local)
        except OSError as exc:
            sock.close()
            raise UsageError(
                f"{self.spec}: cannot bind {local[0]}:{local[1]}: {exc.strerror or exc}"
            ) from None
        sock.setblocking(False)
        if sys.platform.startswith("linux"):
            # kernel receive times where the kernel gives them; the loop's clock otherwise
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        self.sock = sock
        loop.add_reader(sock.fileno(), self._on_readable)

    @property
    def local_address(self) -> Address:
        assert self.sock is not None
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def describe(self) -> str:
        """The connection string with the port actually bound (for udpin)."""
        if self.spec.mode == "udpin":
            host, port = self.local_address
            return f"udpin:{host}:{port}"
        return str(self.spec)

    @staticmethod
    def _arrival_ns(ancdata: list[tuple[int, int, bytes]], now_ns: int, shift_ns: int) -> int:
        """The kernel's receive time on the monotonic clock (``now_ns`` without one).

        Integer nanoseconds with one wall-to-monotonic shift per batch, so that a batch's
        arrivals stay in order; a float wall clock would jitter them by hundreds of ns.
        """
        for level, kind, data in ancdata:
            if (
                level == socket.SOL_SOCKET
                and kind == _SO_TIMESTAMPNS
                and len(data) >= _TIMESPEC.size
            ):
                sec, nsec = _TIMESPEC.unpack(data[: _TIMESPEC.size])
                arrival = int(sec) * 1_000_000_000 + int(nsec) - shift_ns
                if now_ns - 1_000_000_000 < arrival:  # a wall-clock step: meaningless
                    return min(now_ns, arrival)
        return now_ns

    def _on_readable(self) -> None:
        assert self.sock is not None and self._loop is not None
        shift_ns = time.time_ns() - time.monotonic_ns()
        for _ in range(64):  # bounded: let timers run between bursts
            try:
                data, ancdata, _flags, addr = self.sock.recvmsg(65536, 64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # ICMP errors reported on the socket (peer not there yet): keep going
                self.send_errors += 1
                return
            arrival_ns = self._arrival_ns(ancdata, time.monotonic_ns(), shift_ns)
            self.received += 1
            address = (str(addr[0]), int(addr[1]))
            if self.spec.mode == "udpin" and self.learn_peer:
                self.peer = address
            # the loop's clock is time.monotonic(), in seconds
            self.on_datagram(data, address, arrival_ns / 1e9)

    def adopt_peer(self, address: Address) -> None:
        """Answer ``address`` from now on (``udpin`` only; ``udpout`` keeps its target)."""
        if self.spec.mode == "udpin":
            self.peer = address

    def send(self, data: bytes) -> bool:
        """Send to the peer; False when no peer is known yet or the send failed."""
        if self.sock is None or self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    def send_to(self, data: bytes, address: Address) -> bool:
        """Send to ``address`` (an endpoint that serves several peers); False on failure."""
        if self.sock is None:
            return False
        try:
            self.sock.sendto(data, address)
        except OSError:
            self.send_errors += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        if self.sock is not None:
            if self._loop is not None and not self._loop.is_closed():
                self._loop.remove_reader(self.sock.fileno())
            self.sock.close()
            self.sock = None
