"""The thin asyncio adapter: the only code that touches sockets or the event loop's clock.

:class:`DatagramEndpoint` binds a UDP socket (127.0.0.1 unless told otherwise), hands each
received datagram with its source address and receive time (read when the datagram is read
from the socket) to a callback, and sends to a peer. With ``adopt_peer`` it sends to the source of the first datagram it hears (as PX4 does
on its UDP links); until then, to ``remote``. It runs on an asyncio loop (``open``) or on
a :class:`~offboard.transport.poller.Poller` (``bind(..., loop=poller)``, plant-sitl's own loop).
"""

from __future__ import annotations

import asyncio
import errno
import os
import socket
import struct
from collections import deque
from typing import Callable, Optional

from ..program import UsageError

Addr = tuple[str, int]
OnDatagram = Callable[[bytes, Addr, float], None]
RCVBUF_BYTES = 4 * 1024 * 1024     # capped by net.core.rmem_max


READ_BUF_BYTES = 65536             # the largest UDP datagram fits
READS_PER_WAKEUP = 64              # datagrams read per readiness event, at most (timers run between)


class DatagramEndpoint:
    """A UDP socket on the event loop: ``loop.add_reader`` on the socket itself, not asyncio's
    datagram transport, whose ``recvfrom`` of 256 KiB per datagram costs an allocation (an
    mmap/munmap pair on glibc) for every small MAVLink datagram. Datagrams that are already
    queued are read in the same wake-up; a send the kernel cannot take now (EAGAIN) is
    queued and written when the socket is writable, in order."""

    def __init__(self, on_datagram: OnDatagram, clock_now: Callable[[], float],
                 remote: Optional[Addr] = None, adopt_peer: bool = True):
        self.on_datagram = on_datagram
        self.now = clock_now
        self.remote = remote
        self.adopt_peer = adopt_peer
        self.peer_adopted = False
        self.local: Addr | None = None
        self.received = 0
        self.wakeups = 0                   # readiness events that read at least one datagram
        self.sent = 0
        self.send_errors = 0
        self.last_error: Exception | None = None
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._buf = bytearray(READ_BUF_BYTES)
        self._view = memoryview(self._buf)
        self._backlog: deque = deque()
        self._reading = True

    @classmethod
    async def open(cls, local: Addr, on_datagram: OnDatagram, clock_now: Callable[[], float],
                   remote: Optional[Addr] = None, adopt_peer: bool = True,
                   in_use_hint: str = "") -> "DatagramEndpoint":
        """Bind ``local`` on the running asyncio loop."""
        return cls.bind(local, on_datagram, clock_now, remote, adopt_peer,
                        loop=asyncio.get_running_loop(), in_use_hint=in_use_hint)

    @classmethod
    def bind(cls, local: Addr, on_datagram: OnDatagram, clock_now: Callable[[], float],
             remote: Optional[Addr] = None, adopt_peer: bool = True, *, loop,
             in_use_hint: str = "") -> "DatagramEndpoint":
        """Bind ``local`` on ``loop``: an asyncio loop, or anything with its ``add_reader``,
        ``remove_reader``, ``add_writer``, ``remove_writer`` and ``is_closed`` (e.g.
        :class:`offboard.transport.poller.Poller`). A port in use raises :class:`BindError`
        (``in_use_hint`` says what to do)."""
        return cls.adopt(bind_udp_socket(local, in_use_hint), on_datagram, clock_now, remote,
                         adopt_peer, loop=loop)

    @classmethod
    def adopt(cls, sock: socket.socket, on_datagram: OnDatagram, clock_now: Callable[[], float],
              remote: Optional[Addr] = None, adopt_peer: bool = True, *, loop) -> "DatagramEndpoint":
        """Serve ``sock`` (bound by :func:`bind_udp_socket`) on ``loop``; it is closed if that
        fails, and by :meth:`close`."""
        ep = cls(on_datagram, clock_now, remote, adopt_peer)
        try:
            sock.setblocking(False)
            loop.add_reader(sock.fileno(), ep._read_ready)
        except BaseException:
            sock.close()
            raise
        ep._sock = sock
        ep._loop = loop
        h, p = sock.getsockname()[:2]
        ep.local = (h, p)
        return ep

    @property
    def is_open(self) -> bool:
        return self._sock is not None

    def _read_ready(self) -> bool:
        """Read what is queued, READS_PER_WAKEUP datagrams at most; True if that many were
        read (more may be waiting)."""
        sock = self._sock
        view = self._view
        for k in range(READS_PER_WAKEUP):
            if sock is not self._sock or sock is None:      # closed by the callback
                return False
            try:
                n, addr = sock.recvfrom_into(self._buf)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError as exc:              # e.g. an ICMP error reported on the socket
                self.send_errors += 1
                self.last_error = exc
                return False
            if not k:
                self.wakeups += 1
            self._on_datagram(bytes(view[:n]), (addr[0], addr[1]))
        return True

    def pause_reading(self) -> None:
        """Datagrams are no longer handed over as they arrive: they wait in the socket's
        receive queue until ``read_now()`` or ``resume_reading()``."""
        if self._sock is not None and self._reading:
            self._loop.remove_reader(self._sock.fileno())
            self._reading = False

    def resume_reading(self) -> None:
        if self._sock is not None and not self._reading:
            self._loop.add_reader(self._sock.fileno(), self._read_ready)
            self._reading = True

    def read_now(self, max_rounds: int = 64) -> None:
        """Hand over the datagrams already queued, in order, as the reader would."""
        for _ in range(max_rounds):
            if not self._read_ready():
                return

    def _on_datagram(self, data: bytes, addr: Addr) -> None:
        self.received += 1
        if self.adopt_peer and not self.peer_adopted:
            self.remote = addr
            self.peer_adopted = True
        self.on_datagram(data, addr, self.now())

    def sendto(self, data: bytes, addr: Optional[Addr] = None) -> bool:
        """Send one datagram to ``addr`` (default: the peer). False if there is nowhere to send
        or the socket refused it (counted in ``send_errors``)."""
        return self.sendto_many((data,), addr) == 1

    def sendto_many(self, datagrams, addr: Optional[Addr] = None) -> int:
        """``sendto`` for each datagram in turn (one datagram each, in order); returns how
        many were sent or queued (the others are counted in ``send_errors``)."""
        dest = addr or self.remote
        sock = self._sock
        if sock is None or dest is None:
            return 0
        n = 0
        backlog = self._backlog
        for data in datagrams:
            if backlog:
                backlog.append((data, dest))
            else:
                try:
                    sock.sendto(data, dest)
                except (BlockingIOError, InterruptedError):
                    backlog.append((data, dest))
                    self._loop.add_writer(sock.fileno(), self._write_ready)
                except OSError as exc:
                    self.send_errors += 1
                    self.last_error = exc
                    continue
            n += 1
        self.sent += n
        return n

    def _write_ready(self) -> None:
        sock = self._sock
        q = self._backlog
        while q and sock is not None:
            data, dest = q[0]
            try:
                sock.sendto(data, dest)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self.send_errors += 1
                self.last_error = exc
            q.popleft()
        if sock is not None:
            self._loop.remove_writer(sock.fileno())

    def queued_bytes(self) -> int:
        """Size of the next datagram waiting in the socket's receive queue (0: none), as the
        kernel reports it (FIONREAD); -1 if it cannot tell."""
        sock = self._sock
        if sock is None:
            return -1
        try:
            import fcntl
            import termios
            return struct.unpack("i", fcntl.ioctl(sock.fileno(), termios.FIONREAD, b"\0" * 4))[0]
        except (ImportError, OSError):
            return -1

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped for this socket (receive queue full, ...): the
        ``drops`` column of /proc/net/udp for the socket's inode; None where unavailable."""
        sock = self._sock
        if sock is None:
            return None
        try:
            inode = str(os.fstat(sock.fileno()).st_ino)
        except OSError:
            return None
        for table in ("/proc/net/udp", "/proc/net/udp6"):
            for cols in _proc_udp_rows(table) or ():
                if len(cols) >= 13 and cols[9] == inode:
                    try:
                        return int(cols[12])
                    except ValueError:      # a malformed table: the next one, never a raise
                        break               # (this runs in run_core's finally)
        return None

    def close(self) -> None:
        sock = self._sock
        if sock is not None:
            self._sock = None
            if self._loop is not None and not self._loop.is_closed():
                self._loop.remove_reader(sock.fileno())
                self._loop.remove_writer(sock.fileno())
            sock.close()
            self._backlog.clear()


class BindError(UsageError, OSError):
    """A UDP socket could not be bound (``errno`` as the OSError's): the message names the
    address and, for a port in use, what to do."""

    def __init__(self, host: str, port: int, exc: OSError, hint: str = ""):
        self.host, self.port = host, port
        self.in_use = exc.errno == errno.EADDRINUSE
        if self.in_use:
            text = f"UDP port {host}:{port} is in use by another program"
        else:
            text = f"cannot bind UDP {host}:{port}: {exc.strerror or exc}"
        super().__init__(exc.errno, text + (f": {hint}" if hint else ""))

    def __str__(self) -> str:
        return self.strerror


def bind_udp_socket(local: Addr, in_use_hint: str = "") -> socket.socket:
    """A UDP socket bound to ``local``, exclusively: no SO_REUSEADDR (with it, a second
    program on the same port binds silently and takes the first one's datagrams, and so its
    vehicle). Any OSError of the bind becomes a :class:`BindError` naming the address."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        try:
            # a burst (or a moment descheduled on a loaded machine) must queue, not drop:
            # the default ~200 kB holds only ~250 small datagrams (RcvbufErrors otherwise)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:
            pass
        try:
            sock.bind(local)
        except OSError as exc:
            raise BindError(local[0], local[1], exc, in_use_hint) from None
    except BaseException:
        sock.close()
        raise
    return sock


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that is free right now on ``host`` (for tests and ``offboard demo``)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, 0))
        return s.getsockname()[1]
    finally:
        s.close()


def free_udp_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct UDP ports free right now on ``host`` (the kernel may hand the same
    ephemeral port out twice in a row once it is closed)."""
    ports: list[int] = []
    while len(ports) < n:
        p = free_udp_port(host)
        if p not in ports:
            ports.append(p)
    return ports


def _proc_udp_rows(table: str) -> list[list[str]] | None:
    """The socket rows of a Linux UDP table (/proc/net/udp[6]) split into columns, or None
    where it cannot be read."""
    try:
        with open(table) as f:
            return [line.split() for line in f][1:]
    except OSError:
        return None


def udp_port_bound(port: int, host: str = "127.0.0.1") -> bool | None:
    """Whether a UDP socket is bound to ``host:port`` right now (Linux /proc/net/udp), or
    None where that cannot be read."""
    rows = _proc_udp_rows("/proc/net/udp")
    if rows is None:
        return None
    want_port = f"{port:04X}"
    want_host = f"{struct.unpack('<I', socket.inet_aton(host))[0]:08X}"
    for cols in rows:
        if len(cols) >= 2:
            h, _, p = cols[1].partition(":")
            if p == want_port and h in (want_host, "00000000"):
                return True
    return False
