"""Thin asyncio transports for MAVLink: bytes in, bytes out, no MAVLink knowledge.

The only async code in ``stt_offboard.link``. Addresses (see docs/link.md):

* ``udpin:HOST:PORT``  bind HOST:PORT and listen; replies go to the last sender
  (PX4 SITL's onboard link sends to 14540: ``udpin:0.0.0.0:14540``).
* ``udpout:HOST:PORT`` send to HOST:PORT from an ephemeral local port; datagrams from any
  sender are received (as pymavlink's ``udpout``).
* ``tcp:HOST:PORT``    TCP client (stream: frames may be split across reads).
* ``serial:DEVICE:BAUD`` e.g. ``serial:/dev/ttyACM0:921600`` (pyserial, POSIX only: the fd is
  non-blocking and served by ``loop.add_reader``/``add_writer``).

Receive side: a bounded queue per transport; on overflow the *oldest* chunk is dropped and
counted (``rx_dropped``), because for telemetry the newest data is the valuable data and a
stalled consumer must not grow memory. ``recv()`` raises ``TransportClosed`` once the transport
is closed and drained. ``send()`` never blocks and never raises for network trouble: failures
are counted (``tx_errors``) — the protocol layer decides what a silent link means.

UDP is read straight from a non-blocking socket on ``loop.add_reader``, up to ``UDP_READ_BATCH``
datagrams per wake-up (asyncio's datagram transport reads one per event-loop iteration, which at
15,000 datagrams/s was most of the app's CPU), with ``SO_RCVBUF`` raised to
``UDP_RCVBUF_BYTES`` so a 1,000-datagram burst fits in the kernel. Datagrams the kernel dropped
anyway are in ``UdpTransport.kernel_drops()`` (Linux, ``/proc/net/udp``).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import ipaddress
import itertools
import math
import os
import re
import socket
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from stt_offboard.link.recvmmsg import MultiReceiver

__all__ = [
    "AddressError",
    "LinkAddress",
    "SerialTransport",
    "TcpTransport",
    "Transport",
    "TransportClosed",
    "TransportStats",
    "UdpTransport",
    "open_transport",
    "parse_address",
]

Scheme = Literal["udpin", "udpout", "tcp", "serial"]
_SCHEMES: tuple[Scheme, ...] = ("udpin", "udpout", "tcp", "serial")
DEFAULT_RX_QUEUE = 1024  # chunks; ~3 s of PX4's onboard telemetry at ~350 msg/s
UDP_RX_QUEUE = 8192  # datagrams: a 1,000-obstacle burst plus 0.5 s of 5,000 msg/s filler
UDP_RCVBUF_BYTES = 4 << 20  # asked for; Linux caps it at net.core.rmem_max (and doubles it)
UDP_READ_BATCH = 256  # datagrams read per readable wake-up before yielding to the loop
READ_NOW_MAX = 8 * UDP_READ_BATCH  # read_now reads until the socket is empty, at most this
_UDP_MAX_DATAGRAM = 65536
_SERIAL_READ_MAX = 4096
_STANDARD_BAUDS = frozenset(
    {
        9600,
        19200,
        38400,
        57600,
        115200,
        230400,
        460800,
        500000,
        921600,
        1000000,
        1500000,
        2000000,
        3000000,
    }
)


class AddressError(ValueError):
    """A link address could not be parsed (the message quotes it and says what is wrong)."""


class TransportClosed(ConnectionError):
    """The transport was closed (locally, or the peer closed the TCP/serial link)."""


@dataclass(frozen=True, slots=True)
class LinkAddress:
    scheme: Scheme
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial:{self.device}:{self.baud}"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}:{host}:{self.port}"


def _parse_port(text: str, address: str, *, allow_zero: bool) -> int:
    low = 0 if allow_zero else 1
    if not re.fullmatch(r"[0-9]{1,5}", text) or not low <= int(text) <= 65535:
        raise AddressError(f"link address {address!r}: port must be {low}..65535, got {text!r}")
    return int(text)


def _parse_host_port(rest: str, address: str, *, allow_zero: bool) -> tuple[str, int]:
    m = re.fullmatch(r"\[([^\]]+)\]:([^:]*)", rest) or re.fullmatch(r"([^:\[\]]*):([^:]*)", rest)
    if m is None:
        raise AddressError(f"link address {address!r}: expected HOST:PORT after the scheme")
    host, port = m.group(1), m.group(2)
    if not host:
        raise AddressError(f"link address {address!r}: empty host")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        if not re.fullmatch(r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?", host):
            raise AddressError(f"link address {address!r}: invalid host {host!r}") from None
    return host, _parse_port(port, address, allow_zero=allow_zero)


def parse_address(address: str) -> LinkAddress:
    """Parse ``udpin:H:P``, ``udpout:H:P``, ``tcp:H:P`` or ``serial:DEV:BAUD``.

    ``scheme://`` (MAVSDK style) is accepted as a synonym for ``scheme:``. IPv6 hosts go in
    brackets: ``udpin:[::1]:14540``.

    Raises:
        AddressError: naming the address and the part that is wrong.
    """
    if not isinstance(address, str) or not address.strip():
        raise AddressError(f"link address {address!r}: empty")
    text = address.strip()
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise AddressError(
            f"link address {address!r}: missing scheme; use one of "
            + ", ".join(f"{s}:" for s in _SCHEMES)
        )
    if rest.startswith("//"):
        rest = rest[2:]
    scheme = scheme.lower()
    if scheme not in _SCHEMES:
        raise AddressError(
            f"link address {address!r}: unknown scheme {scheme!r}; use one of {', '.join(_SCHEMES)}"
        )
    if scheme == "serial":
        device, sep, baud = rest.rpartition(":")
        if not sep or not device:
            raise AddressError(f"link address {address!r}: expected serial:DEVICE:BAUD")
        if not re.fullmatch(r"[0-9]+", baud) or int(baud) <= 0:
            raise AddressError(
                f"link address {address!r}: baud must be a positive integer, got {baud!r}"
            )
        return LinkAddress("serial", device=device, baud=int(baud))
    # udpin may bind port 0 (ephemeral; read it back from local_address): tests, fakes.
    host, port = _parse_host_port(rest, address, allow_zero=scheme == "udpin")
    return LinkAddress(scheme, host=host, port=port)


@dataclass(slots=True)
class TransportStats:
    rx_chunks: int = 0
    rx_bytes: int = 0
    rx_dropped: int = 0  # chunks dropped because the consumer fell behind
    tx_chunks: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0  # OS errors on send (e.g. ICMP port unreachable)
    tx_no_peer: int = 0  # udpin: nothing to reply to yet
    rx_wakeups: int = 0  # socket reads (UDP): rx_chunks / rx_wakeups = datagrams per read
    rx_truncated: int = 0  # UDP datagrams longer than recvmmsg's slot, dropped (recvmmsg.py)
    rcvbuf_bytes: int = 0  # the socket's SO_RCVBUF as granted by the kernel (UDP)
    last_error: str = ""
    peers: dict[Any, int] = field(default_factory=dict)  # udp sender -> datagrams


class Transport(Protocol):
    """What the runtime uses: ``datagram`` tells it to call ``receive_datagram``."""

    address: LinkAddress
    datagram: bool
    stats: TransportStats

    def send(self, data: bytes) -> None: ...

    async def recv(self) -> bytes: ...

    def close(self) -> None: ...


class _RxQueue:
    """Bounded drop-oldest queue of byte chunks with an awaitable get. Each chunk keeps its
    receive stamp (event-loop time; ``UdpTransport._read`` says which), ``take`` a batch's."""

    def __init__(self, maxlen: int, stats: TransportStats) -> None:
        if maxlen < 1:
            raise ValueError(f"rx queue size must be >= 1, got {maxlen}")
        self._items: collections.deque[bytes] = collections.deque()
        self._times: collections.deque[float] = collections.deque()  # stamp per chunk
        self._maxlen = maxlen
        self._stats = stats
        self._waiter: asyncio.Future[None] | None = None
        self.closed = False

    def put(self, data: bytes, t_s: float | None = None) -> None:
        self.put_many([data], t_s)

    def put_many(self, chunks: list[bytes], t_s: float | None = None) -> None:
        """Append the chunks stamped ``t_s`` (loop time; None: now) in order, the oldest
        dropped (counted) beyond ``maxlen``, with one wake-up (a socket read's whole batch;
        ``put`` is a batch of one)."""
        if self.closed or not chunks:
            return
        if t_s is None:
            t_s = asyncio.get_running_loop().time()
        items, times = self._items, self._times
        items.extend(chunks)
        times.extend(itertools.repeat(t_s, len(chunks)))
        over = len(items) - self._maxlen
        if over > 0:  # drop the oldest
            for _ in range(over):
                items.popleft()
                times.popleft()
            self._stats.rx_dropped += over
        self._stats.rx_chunks += len(chunks)
        self._stats.rx_bytes += sum(map(len, chunks))
        self._wake()

    def close(self) -> None:
        self.closed = True
        self._wake()

    def _wake(self) -> None:
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    async def wait(self) -> None:
        """Until a chunk is queued (TransportClosed once closed and drained)."""
        while not self._items:
            if self.closed:
                raise TransportClosed("transport closed")
            self._waiter = asyncio.get_running_loop().create_future()
            try:
                await self._waiter
            finally:
                self._waiter = None

    async def get(self) -> bytes:
        await self.wait()
        self._times.popleft()
        return self._items.popleft()

    def get_nowait(self) -> bytes | None:
        if not self._items:
            return None
        self._times.popleft()
        return self._items.popleft()

    def oldest_t_s(self) -> float | None:
        """Stamp of the oldest queued chunk (None: empty)."""
        return self._times[0] if self._times else None

    def take(self, max_chunks: int) -> tuple[float, list[bytes]]:
        """Up to ``max_chunks`` of the oldest chunks and the stamp of the first of them (the
        queue must not be empty; stamps never decrease, so it is the smallest)."""
        items, times = self._items, self._times
        t0 = times[0]
        n = min(max_chunks, len(items))
        if n == len(items):
            out = list(items)
            items.clear()
            times.clear()
            return t0, out
        out = [items.popleft() for _ in range(n)]
        for _ in range(n):
            times.popleft()
        return t0, out


class _UdpProtocol(asyncio.DatagramProtocol):
    """Fallback for event loops without ``add_reader`` (Windows' proactor)."""

    def __init__(self, owner: UdpTransport) -> None:
        self._owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self._owner._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP errors on a UDP socket
        self._owner._on_error(exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self._owner._rx.close()


class UdpTransport:
    """``udpin`` (listen, reply to the last sender) or ``udpout`` (send to a fixed peer)."""

    datagram = True

    def __init__(self, address: LinkAddress, rx_queue: int = UDP_RX_QUEUE, *,
                 read_interval_s: float = 0.0) -> None:
        if address.scheme not in ("udpin", "udpout"):
            raise AddressError(f"UdpTransport needs udpin/udpout, got {address}")
        if not (math.isfinite(read_interval_s) and read_interval_s >= 0):
            raise ValueError(f"read_interval_s must be finite and >= 0, got {read_interval_s!r}")
        self.address = address
        # Paced reading (see _on_readable): after a read, the socket is not read again for
        # this long unless read_now() is called; 0: on every readable wake-up.
        self.read_interval_s = read_interval_s
        self._reader_on = False
        self._rearm_handle: asyncio.TimerHandle | None = None
        self._t_empty = -math.inf  # loop time the socket was last read empty
        self._multi: MultiReceiver | None = None  # recvmmsg reader (Linux, IPv4)
        self._last_stamp = -math.inf
        self.stats = TransportStats()
        self._rx = _RxQueue(rx_queue, self.stats)
        self._transport: asyncio.DatagramTransport | None = None  # fallback path only
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closed = False
        self.peer: Any = (address.host, address.port) if address.scheme == "udpout" else None

    async def open(self) -> UdpTransport:
        loop = asyncio.get_running_loop()
        a = self.address
        local: Any
        family = socket.AF_INET
        if a.scheme == "udpin":
            local = (a.host, a.port)
            try:
                infos = await loop.getaddrinfo(a.host, a.port, type=socket.SOCK_DGRAM,
                                               flags=socket.AI_PASSIVE)
                family = infos[0][0]
                local = infos[0][4][:2]
            except OSError as exc:
                raise OSError(f"cannot open {a}: {exc}") from exc
        else:
            # Resolve once: sendto() with a host name would block on DNS at every datagram.
            try:
                infos = await loop.getaddrinfo(a.host, a.port, type=socket.SOCK_DGRAM)
            except OSError as exc:
                raise OSError(f"cannot resolve {a}: {exc}") from exc
            family, _, _, _, sockaddr = infos[0]
            self.peer = sockaddr[:2]
            local = ("::", 0) if family == socket.AF_INET6 else ("0.0.0.0", 0)
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
            self.stats.rcvbuf_bytes = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
            sock.bind(local)
        except OSError as exc:
            sock.close()
            raise OSError(exc.errno, f"cannot open {a}: {exc.strerror or exc}") from exc
        self._t_empty = loop.time()
        self._multi = MultiReceiver.create(sock)
        try:
            loop.add_reader(sock.fileno(), self._on_readable)
            self._reader_on = True
        except NotImplementedError:  # proactor loop: asyncio's one-datagram-per-read transport
            transport, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self),
                                                               sock=sock)
            self._transport = transport
        self._sock, self._loop = sock, loop
        return self

    @property
    def local_address(self) -> tuple[str, int]:
        if self._sock is None or self._closed:
            raise TransportClosed(f"{self.address} is not open")
        sockname = self._sock.getsockname()
        return (str(sockname[0]), int(sockname[1]))

    def _on_readable(self) -> None:
        """The reader's wake-up: read what is queued in the kernel (``_read``). With
        ``read_interval_s`` > 0 the reader then stays off for that long, so a stream of
        15,000 datagrams/s is read in a few hundred gulps a second instead of a wake-up per
        few datagrams (the per-wake-up Python is what costs); the kernel holds what arrives
        meanwhile (``SO_RCVBUF``)."""
        if self._sock is None:
            return
        self._read(prompt=True)
        if self.read_interval_s > 0 and self._reader_on and self._loop is not None:
            self._loop.remove_reader(self._sock.fileno())
            self._reader_on = False
            self._rearm_handle = self._loop.call_later(self.read_interval_s, self._rearm)

    def _rearm(self) -> None:
        """End of a pause: read what waited; if anything had, pause again (a steady stream is
        read once per interval), else listen again (the next datagram is read on arrival)."""
        self._rearm_handle = None
        if self._closed or self._sock is None or self._loop is None:
            return
        if self._read(prompt=False):
            self._rearm_handle = self._loop.call_later(self.read_interval_s, self._rearm)
            return
        self._loop.add_reader(self._sock.fileno(), self._on_readable)
        self._reader_on = True

    def read_now(self) -> None:
        """Read what the socket holds now, paused or not (the control tick calls this just
        before it reads the vehicle's state, so the newest pose is used): until it is empty,
        up to READ_NOW_MAX datagrams (then the queue's drop-oldest rule has the rest)."""
        if self._sock is None or self._closed or self._transport is not None:
            return
        for _ in range(READ_NOW_MAX // UDP_READ_BATCH):
            if self._read(prompt=False) < UDP_READ_BATCH:
                return

    def _read(self, prompt: bool) -> int:
        """Read up to UDP_READ_BATCH datagrams (what is queued in the kernel, usually) and
        queue them with one wake-up. At 15,000 datagrams/s (tools/bench_rx.py) the
        per-datagram Python around the syscall is what costs: one loop, peers counted per run
        of one address, the queue fed once per read.

        Stamp (the receive time the session gets): on a ``prompt`` read (the reader's own
        wake-up: they arrived since the loop last polled) the read time, as every read was
        before pacing; otherwise the time the socket was last read empty, a lower bound of
        their arrival, so the ages computed from it are upper bounds. Stamps never decrease.
        Returns how many datagrams it read."""
        sock = self._sock
        if sock is None:
            return 0
        t = self._loop.time() if self._loop is not None else 0.0
        self.stats.rx_wakeups += 1
        got: list[bytes] = []
        runs: list[tuple[Any, int]] = []  # (sender, datagrams in a row from it)
        drained = False
        multi = self._multi
        if multi is not None:  # recvmmsg: many per system call (link/recvmmsg.py)
            try:
                got, runs, drained = multi.receive(UDP_READ_BATCH)
            except OSError as exc:
                self._on_error(exc)
            self.stats.rx_truncated = multi.truncated
        else:
            recvfrom = sock.recvfrom
            run_addr: Any = None
            run = 0
            try:
                for _ in range(UDP_READ_BATCH):
                    data, addr = recvfrom(_UDP_MAX_DATAGRAM)
                    got.append(data)
                    if addr != run_addr:
                        if run:
                            runs.append((run_addr, run))
                        run_addr, run = addr, 0
                    run += 1
            except (BlockingIOError, InterruptedError):
                drained = True
            except OSError as exc:  # ICMP port unreachable from an earlier send, etc.
                self._on_error(exc)
            if run:
                runs.append((run_addr, run))
        stamp = max(t if prompt else self._t_empty, self._last_stamp)
        if drained:
            self._t_empty = t
        if got:
            self._last_stamp = stamp
        self._deliver(got, runs, stamp)
        return len(got)

    def _deliver(self, chunks: list[bytes], runs: list[tuple[Any, int]],
                 t_s: float | None = None) -> None:
        """Queue received datagrams: counted per sender, and a ``udpin`` replies to the last
        one (both read paths come here)."""
        peers = self.stats.peers
        for addr, n in runs:
            peers[addr] = peers.get(addr, 0) + n
        if runs and self.address.scheme == "udpin":
            self.peer = runs[-1][0]
        self._rx.put_many(chunks, t_s)

    def _on_error(self, exc: Exception) -> None:
        self.stats.tx_errors += 1
        self.stats.last_error = repr(exc)

    def _on_datagram(self, data: bytes, addr: Any) -> None:  # the proactor fallback's path
        self._deliver([data], [(addr, 1)])

    def send(self, data: bytes) -> None:
        if not data:
            return
        if self._sock is None or self._closed:
            self.stats.tx_errors += 1
            self.stats.last_error = "send on a closed transport"
            return
        if self.peer is None:
            self.stats.tx_no_peer += 1
            return
        try:
            if self._transport is not None:
                self._transport.sendto(data, self.peer)
            else:
                self._sock.sendto(data, self.peer)
        except OSError as exc:  # BlockingIOError too: a full send buffer drops the datagram
            self._on_error(exc)
            return
        self.stats.tx_chunks += 1
        self.stats.tx_bytes += len(data)

    async def recv(self) -> bytes:
        return await self._rx.get()

    def recv_nowait(self) -> bytes | None:
        return self._rx.get_nowait()

    async def wait_data(self) -> None:
        """Until a datagram is queued (not taking it: ``take_datagrams``)."""
        await self._rx.wait()

    def oldest_t_s(self) -> float | None:
        """Receive stamp of the oldest queued datagram (None: nothing queued)."""
        return self._rx.oldest_t_s()

    def take_datagrams(self, max_n: int) -> tuple[float, list[bytes]] | None:
        """Up to ``max_n`` queued datagrams, oldest first, with the first one's receive stamp
        (``_read``: each arrived no earlier on a paced read); None when nothing is queued."""
        return self._rx.take(max_n) if self._rx.oldest_t_s() is not None else None

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped on this socket (receive buffer full); None if unknown.

        Linux only: the ``drops`` column of /proc/net/udp{,6} for this socket's inode."""
        if self._sock is None or self._closed:
            return None
        try:
            inode = str(os.fstat(self._sock.fileno()).st_ino)
        except OSError:
            return None
        for name in ("/proc/net/udp", "/proc/net/udp6"):
            try:
                with open(name, encoding="ascii") as f:
                    next(f, None)
                    for line in f:
                        cols = line.split()
                        if len(cols) >= 13 and cols[9] == inode:
                            return int(cols[12])
            except OSError:
                continue
        return None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._rearm_handle is not None:
            self._rearm_handle.cancel()
            self._rearm_handle = None
        if self._transport is not None:
            self._transport.close()
        elif self._sock is not None:
            if self._loop is not None and not self._loop.is_closed() and self._reader_on:
                with contextlib.suppress(Exception):
                    self._loop.remove_reader(self._sock.fileno())
                self._reader_on = False
            self._multi = None
            self._sock.close()
        self._rx.close()


class TcpTransport:
    """TCP client; a stream, so frames may arrive split (use ``MavlinkCodec.receive``)."""

    datagram = False

    def __init__(self, address: LinkAddress, rx_queue: int = DEFAULT_RX_QUEUE) -> None:
        if address.scheme != "tcp":
            raise AddressError(f"TcpTransport needs tcp:, got {address}")
        self.address = address
        self.stats = TransportStats()
        self._rx = _RxQueue(rx_queue, self.stats)
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._pump: asyncio.Task[None] | None = None

    async def open(self, timeout_s: float = 5.0) -> TcpTransport:
        try:
            async with asyncio.timeout(timeout_s):
                self._reader, self._writer = await asyncio.open_connection(
                    self.address.host, self.address.port
                )
        except (OSError, TimeoutError) as exc:
            raise OSError(f"cannot connect {self.address}: {exc!r}") from exc
        # One reader task per connection, owned here and cancelled by close().
        self._pump = asyncio.get_running_loop().create_task(self._read_loop())
        return self

    async def _read_loop(self) -> None:
        assert self._reader is not None
        try:
            while True:
                chunk = await self._reader.read(65536)
                if not chunk:
                    break
                self._rx.put(chunk)
        except OSError as exc:
            self.stats.last_error = repr(exc)
        finally:
            self._rx.close()

    def send(self, data: bytes) -> None:
        if not data:
            return
        if self._writer is None or self._writer.is_closing():
            self.stats.tx_errors += 1
            self.stats.last_error = "send on a closed transport"
            return
        self._writer.write(data)
        self.stats.tx_chunks += 1
        self.stats.tx_bytes += len(data)

    async def recv(self) -> bytes:
        return await self._rx.get()

    def close(self) -> None:
        if self._pump is not None:
            self._pump.cancel()
        if self._writer is not None:
            self._writer.close()
        self._rx.close()


class SerialTransport:
    """Serial port via pyserial; POSIX only (non-blocking fd on the event loop)."""

    datagram = False

    def __init__(self, address: LinkAddress, rx_queue: int = DEFAULT_RX_QUEUE) -> None:
        if address.scheme != "serial":
            raise AddressError(f"SerialTransport needs serial:, got {address}")
        self.address = address
        self.stats = TransportStats()
        self._rx = _RxQueue(rx_queue, self.stats)
        self._serial: Any = None
        self._fd = -1
        self._tx_pending = bytearray()
        self._loop: asyncio.AbstractEventLoop | None = None

    async def open(self) -> SerialTransport:
        if os.name != "posix":
            raise OSError(f"{self.address}: serial transport needs a POSIX event loop")
        import serial  # pyserial; imported here so UDP users do not need it

        try:
            self._serial = serial.Serial(
                self.address.device, self.address.baud, timeout=0, write_timeout=0
            )
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"cannot open {self.address}: {exc}") from exc
        if self.address.baud not in _STANDARD_BAUDS:
            self.stats.last_error = f"non-standard baud {self.address.baud}"
        self._fd = self._serial.fileno()
        os.set_blocking(self._fd, False)
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._fd, self._on_readable)
        return self

    def _on_readable(self) -> None:
        try:
            data = os.read(self._fd, _SERIAL_READ_MAX)
        except BlockingIOError:
            return
        except OSError as exc:  # device unplugged
            self.stats.last_error = repr(exc)
            self.close()
            return
        if not data:
            self.close()
            return
        self._rx.put(data)

    def send(self, data: bytes) -> None:
        if not data:
            return
        if self._fd < 0:
            self.stats.tx_errors += 1
            self.stats.last_error = "send on a closed transport"
            return
        had_pending = bool(self._tx_pending)
        self._tx_pending += data
        self.stats.tx_chunks += 1
        if not had_pending:
            self._on_writable()

    def _on_writable(self) -> None:
        assert self._loop is not None
        try:
            n = os.write(self._fd, self._tx_pending)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self.stats.tx_errors += 1
            self.stats.last_error = repr(exc)
            self._tx_pending.clear()
            self._loop.remove_writer(self._fd)
            return
        self.stats.tx_bytes += n
        del self._tx_pending[:n]
        if self._tx_pending:
            self._loop.add_writer(self._fd, self._on_writable)
        else:
            self._loop.remove_writer(self._fd)

    async def recv(self) -> bytes:
        return await self._rx.get()

    def close(self) -> None:
        if self._fd >= 0 and self._loop is not None:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)
        self._fd = -1
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
            self._serial = None
        self._rx.close()


async def open_transport(
    address: str | LinkAddress, *, rx_queue: int | None = None, udp_read_interval_s: float = 0.0
) -> UdpTransport | TcpTransport | SerialTransport:
    """Parse ``address`` (if a string) and open the matching transport.

    ``rx_queue``: receive queue length in chunks (default ``UDP_RX_QUEUE`` datagrams for UDP,
    ``DEFAULT_RX_QUEUE`` reads for TCP and serial). ``udp_read_interval_s``: UDP's paced
    reading (``UdpTransport.read_interval_s``)."""
    a = parse_address(address) if isinstance(address, str) else address
    if a.scheme in ("udpin", "udpout"):
        return await UdpTransport(a, UDP_RX_QUEUE if rx_queue is None else rx_queue,
                                  read_interval_s=udp_read_interval_s).open()
    rx_queue = DEFAULT_RX_QUEUE if rx_queue is None else rx_queue
    if a.scheme == "tcp":
        return await TcpTransport(a, rx_queue).open()
    return await SerialTransport(a, rx_queue).open()
