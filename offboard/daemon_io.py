"""The daemon's thin asyncio adapter: sockets (or a serial port), the clock, signals and the
.tlog. Everything it decides is decided by :class:`offboard.daemon.DaemonCore`.

Connection URLs (pymavlink's and MAVSDK's forms):

    udpin:HOST:PORT     udpin://HOST:PORT    bind HOST:PORT, answer whoever talks first
    udp:HOST:PORT       udp://HOST:PORT      the same (legacy spellings; udp://:PORT = 0.0.0.0)
    udpout:HOST:PORT    udpout://HOST:PORT   send to HOST:PORT from an ephemeral local port
    /dev/ttyACM0[:BAUD] serial:///dev/ttyACM0[:BAUD]   a serial port (needs pyserial)

MAVSDK refuses ``udpin://:PORT`` (no host); so do we.
"""

from __future__ import annotations

import asyncio
import math
import os
import signal
from array import array
from dataclasses import dataclass
from typing import Callable, Optional

from .program import UsageError
from .transport.clock import MonotonicClock
from .transport.endpoint import DatagramEndpoint, bind_udp_socket
from .transport.tlog import frame_len


class UrlError(UsageError, ValueError):
    """A connection URL that cannot be read."""


@dataclass(frozen=True)
class ConnectionUrl:
    kind: str              # udpin | udpout | serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial {self.device} @ {self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_url(url: str) -> ConnectionUrl:
    u = url.strip()
    if not u:
        raise UrlError("empty connection URL")
    if u.startswith("serial://"):
        return _serial(u[len("serial://"):], url)
    if u.startswith("/") or u.upper().startswith("COM"):
        return _serial(u, url)
    mavsdk = "://" in u
    scheme, sep, rest = u.partition("://" if mavsdk else ":")
    if not sep:
        raise UrlError(f"cannot read connection URL {url!r} (expected e.g. udpin:127.0.0.1:14540)")
    scheme = scheme.lower()
    if scheme not in ("udpin", "udpout", "udp"):
        raise UrlError(f"unsupported scheme {scheme!r} in {url!r} (udpin, udpout, udp, serial)")
    host, sep, port_s = rest.rpartition(":")
    if not sep:
        raise UrlError(f"{url!r}: missing :PORT")
    try:
        port = int(port_s)
    except ValueError:
        raise UrlError(f"{url!r}: port {port_s!r} is not a number") from None
    if not 0 < port < 65536:
        raise UrlError(f"{url!r}: port {port} out of range")
    if not host:
        if mavsdk and scheme == "udpin":
            raise UrlError(f"{url!r}: udpin:// needs a host (use 0.0.0.0 or 127.0.0.1), as MAVSDK")
        if scheme == "udpout":
            raise UrlError(f"{url!r}: udpout needs a host")
        host = "0.0.0.0"
    return ConnectionUrl("udpout" if scheme == "udpout" else "udpin", host, port)


def _serial(rest: str, url: str) -> ConnectionUrl:
    dev, sep, baud_s = rest.rpartition(":")
    if not sep:
        return ConnectionUrl("serial", device=rest)
    try:
        return ConnectionUrl("serial", device=dev, baud=int(baud_s))
    except ValueError:
        raise UrlError(f"{url!r}: baud rate {baud_s!r} is not a number") from None


class StreamFramer:
    """Cuts a byte stream (serial) into whole MAVLink frames, one 'datagram' each."""

    def __init__(self):
        self.buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self.buf += data
        out = []
        b = self.buf
        while True:
            i = 0
            while i < len(b) and b[i] not in (0xFD, 0xFE):
                i += 1
            if i:
                out.append(bytes(b[:i]))      # junk: the codec counts it as discarded
                del b[:i]
            n = frame_len(b, 0)
            if n is None or len(b) < n:
                break
            out.append(bytes(b[:n]))
            del b[:n]
        return out


class LatencyHistogram:
    """Bounded distribution of latencies: bins of ``BIN_S`` (0.1 us) up to ``LINEAR_MAX_S``
    (10 ms), log-spaced bins (0.1 % wide) above, up to ``LOG_MAX_S``; exact count, minimum
    and maximum. A percentile is the order statistics' bin centres (clamped to the exact
    minimum and maximum), interpolated as :func:`_pct` interpolates the sorted values: within
    0.05 us of the exact percentile below 10 ms (the benches print microseconds)."""
    BIN_S = 1e-7
    LINEAR_MAX_S = 1e-2
    LOG_STEP = math.log1p(1e-3)
    LOG_MAX_S = 100.0

    def __init__(self):
        self.n_lin = int(round(self.LINEAR_MAX_S / self.BIN_S))
        self.n_log = int(math.ceil(math.log(self.LOG_MAX_S / self.LINEAR_MAX_S) / self.LOG_STEP)) + 1
        self.counts = array("I", bytes(4 * (self.n_lin + self.n_log)))
        self.n = 0
        self.min = math.inf
        self.max = -math.inf

    def add(self, v: float) -> None:
        if v < self.LINEAR_MAX_S:
            i = int(v / self.BIN_S) if v > 0.0 else 0
        else:
            i = self.n_lin + min(int(math.log(v / self.LINEAR_MAX_S) / self.LOG_STEP), self.n_log - 1)
        self.counts[i] += 1
        self.n += 1
        if v < self.min:
            self.min = v
        if v > self.max:
            self.max = v

    def _centre(self, i: int) -> float:
        if i < self.n_lin:
            c = (i + 0.5) * self.BIN_S
        else:
            c = self.LINEAR_MAX_S * math.exp((i - self.n_lin + 0.5) * self.LOG_STEP)
        return min(max(c, self.min), self.max)

    def percentile(self, p: float) -> Optional[float]:
        if not self.n:
            return None
        import numpy as np
        cum = np.cumsum(np.frombuffer(self.counts, dtype=np.uint32), dtype=np.int64)
        k = (self.n - 1) * p / 100.0
        lo = int(k)
        hi = min(lo + 1, self.n - 1)
        v_lo = self._centre(int(np.searchsorted(cum, lo + 1)))
        v_hi = self._centre(int(np.searchsorted(cum, hi + 1)))
        return v_lo + (v_hi - v_lo) * (k - lo)


class _LoopAccumulator:
    """Exact streaming counters of one selection of setpoints, plus latency histograms."""

    def __init__(self, phases: Optional[frozenset]):
        self.phases = phases
        self.n = 0
        self.t_first = self.t_prev = None
        self.per_mean = 0.0           # Welford over the n - 1 periods
        self.per_m2 = 0.0
        self.cpu_first = self.cpu_last = None      # (process CPU s, user CPU s) when read
        self.cpu_t_first = self.cpu_t_last = None  # the receipt times they were read at
        self.latency = LatencyHistogram()
        self.latency_return = LatencyHistogram()

    def add(self, lat: float, lat_ret: float, recv_s: float, cpu) -> None:
        self.n += 1
        if cpu is not None:
            if self.cpu_first is None:
                self.cpu_first, self.cpu_t_first = cpu, recv_s
            self.cpu_last, self.cpu_t_last = cpu, recv_s
        if self.t_prev is None:
            self.t_first = recv_s
        else:
            d = recv_s - self.t_prev
            delta = d - self.per_mean
            self.per_mean += delta / (self.n - 1)
            self.per_m2 += delta * (d - self.per_mean)
        self.t_prev = recv_s
        self.latency.add(lat)
        self.latency_return.add(lat_ret)


class LoopStats:
    """Real-time figures of the loop, measured by the adapter (never fed back to the core).

    Bounded: per selection of phases (``selections``; by default all setpoints and those of
    the tracking phase) exact counters (setpoints, first and last receipt, period mean and
    standard deviation by Welford's method, the process's CPU time at its first setpoint and
    every ``CPU_EVERY`` setpoints after) and latency histograms (:class:`LatencyHistogram`),
    updated by :meth:`record` per setpoint. (Reading the CPU time is a system call: once per
    setpoint it cost the measured loop about 1 % of a core.)"""
    CPU_EVERY = 25

    def __init__(self, record_cpu: bool = False, selections=None):
        if selections is None:
            from .phases import PHASE_CODES, Phase
            selections = (None, {PHASE_CODES[Phase.TRACK]})
        self.record_cpu = record_cpu
        keys = (None if s is None else frozenset(s) for s in selections)
        self._acc = {key: _LoopAccumulator(key) for key in keys}
        self._n_recorded = 0
        self.time_base_us: Optional[int] = None  # .tlog stamp of the core's time 0 (replay)
        self.endpoint: dict = {}

    def record(self, phase: int, latency_s: float, latency_return_s: float, recv_s: float) -> None:
        """One setpoint: ``latency_s`` from the receipt of its sample to its sendto,
        ``latency_return_s`` to the return of that sendto, ``recv_s`` the sample's receipt
        (core time), ``phase`` the phase code of its trace row (-1: none)."""
        cpu = None
        sel = [a for a in self._acc.values() if a.phases is None or phase in a.phases]
        if self.record_cpu:
            self._n_recorded += 1
            if self._n_recorded % self.CPU_EVERY == 0 or any(a.cpu_first is None for a in sel):
                t = os.times()
                cpu = (t.user + t.system, t.user)
        for acc in sel:
            acc.add(latency_s, latency_return_s, recv_s, cpu)

    def summary(self, phases: Optional[set] = None) -> dict:
        key = None if phases is None else frozenset(phases)
        if key not in self._acc:
            raise ValueError(f"LoopStats keeps no statistics for phases {sorted(phases)} "
                             f"(selections: {[None if k is None else sorted(k) for k in self._acc]})")
        a = self._acc[key]
        out = {"setpoints": a.n}
        if a.n >= 2:
            span = a.t_prev - a.t_first
            out["achieved_rate_hz"] = (a.n - 1) / span if span > 0 else None
            out["period_mean_ms"] = a.per_mean * 1e3
            out["period_jitter_ms"] = math.sqrt(max(a.per_m2, 0.0) / (a.n - 1)) * 1e3
        else:
            out["achieved_rate_hz"] = out["period_mean_ms"] = out["period_jitter_ms"] = None
        if self.record_cpu and a.n >= 2 and a.cpu_first is not None:
            span = a.cpu_t_last - a.cpu_t_first
            out["cpu_frac_one_core"] = (a.cpu_last[0] - a.cpu_first[0]) / span if span > 0 else None
            out["cpu_user_frac_one_core"] = (a.cpu_last[1] - a.cpu_first[1]) / span if span > 0 else None
        for name, h in (("latency_incl_sendto", a.latency_return), ("latency", a.latency)):
            for p in (50, 99):
                out[f"{name}_p{p}_ms"] = h.percentile(p) * 1e3 if h.n else None
        out["latency_max_ms"] = a.latency.max * 1e3 if a.latency.n else None
        return out


def _pct(sorted_vals, p):
    k = (len(sorted_vals) - 1) * p / 100.0
    lo = int(k)
    hi = min(lo + 1, len(sorted_vals) - 1)
    return sorted_vals[lo] + (sorted_vals[hi] - sorted_vals[lo]) * (k - lo)


# PX4 on NuttX reads a UDP datagram into 1000 bytes (mavlink_receiver.cpp, CONFIG_NET; 8000 on
# POSIX): a longer one would be cut
UDP_PAYLOAD_MAX = 1000


def pack_frames(frames, limit: int = UDP_PAYLOAD_MAX) -> list[tuple]:
    """MAVLink frames, in order, grouped into as few datagrams of at most ``limit`` bytes as
    they fit (a frame longer than ``limit`` alone in its own)."""
    groups: list[tuple] = []
    cur: list = []
    size = 0
    for f in frames:
        if cur and size + len(f) > limit:
            groups.append(tuple(cur))
            cur, size = [], 0
        cur.append(f)
        size += len(f)
    if cur:
        groups.append(tuple(cur))
    return groups


async def run_core(core, url: ConnectionUrl, *, tlog=None, clock=None,
                   stats: Optional[LoopStats] = None, ready: Optional[Callable] = None,
                   handle_signals: bool = True, drain: Optional[Callable] = None,
                   link: Optional["Link"] = None) -> int:
    """Run ``core`` on ``url`` until it is done; returns its exit code.

    ``link``: the link already opened by :func:`open_link` (run_core closes it); by default
    run_core opens it.

    Replayable time: the core's time is ``(t_us - time_base_us) / 1e6`` where ``t_us`` is the
    .tlog stamp of the received record (one clock reading serves both) and ``time_base_us``
    the stamp of ``core.start(0.0)`` (kept in ``stats.time_base_us``, written to
    metrics.json); timers fire at the deadline they asked for and before any datagram
    received after it (:func:`offboard.replay.fire_due`), so ``offboard replay`` can feed the
    same calls to a fresh core.

    ``drain(ep)``: a coroutine run after the core is done and before the socket closes
    (datagrams still arriving are tlogged and counted; the core ignores them), e.g. to stop
    the peer and read what it sent until then; the dict it returns joins ``stats.endpoint``."""
    from .replay import fire_due
    clock = clock or MonotonicClock()
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    timer = None
    stats = stats if stats is not None else LoopStats()
    ep: Optional[DatagramEndpoint] = None      # the UDP endpoint, or
    serial_fd: Optional[int] = None            # the serial port's file descriptor
    t0_us = 0              # set when the core starts (below), before any datagram is handled

    def rel(t_us: int) -> float:
        return (t_us - t0_us) / 1e6

    sent_at: list = [None, None]   # the last SET_ATTITUDE_TARGET: handed to sendto, returned
    pending: list = []     # .tlog records of one handled datagram, written once all is sent

    def send_all(frames):
        # over UDP the frames of one core call leave in as few datagrams as they fit
        # (pack_frames), as they follow from one input: a lockstep simulator that wakes on the
        # setpoint reads what came with it in the same wait, not in the next one or that one
        # by the luck of the scheduler; PX4 parses every frame of a datagram in order
        # (most inputs answer nothing or one frame: neither is regrouped)
        if not frames:
            return
        if ep is not None:
            groups = pack_frames(frames) if len(frames) > 1 else (frames,)
        else:
            groups = [(f,) for f in frames]
        for g in groups:
            t = clock.now()
            if ep is not None:
                ok = ep.sendto(g[0] if len(g) == 1 else b"".join(g))
            elif serial_fd is not None:
                os.write(serial_fd, g[0])
                ok = True
            else:
                continue
            for d in g:
                if d[0] == 0xFD and d[7] == 82 and not (d[8] or d[9]):    # SET_ATTITUDE_TARGET
                    sent_at[0] = t
                    sent_at[1] = clock.now()
            if ok and tlog is not None:
                t_us = clock.wall_us()
                pending.extend((t_us, d) for d in g)

    def write_pending():
        # (records are pending only with a tlog)
        if pending:
            w = tlog.write
            for t_us, d in pending:
                w(t_us, d)
            pending.clear()

    def emit(_t, datagrams):
        send_all(datagrams)

    def after():
        nonlocal timer
        if core.done:
            if not done.done():
                done.set_result(core.exit_code)
            return
        dl = core.next_deadline()
        if dl is None:
            return
        delay = max(0.0, dl - rel(clock.wall_us()))
        h = timer
        # keep a timer that fires no later than needed (firing early costs one idle call);
        # re-arming on every datagram would churn the event loop's heap
        if h is not None and not h.cancelled() and h.when() <= loop.time() + delay + 1e-6:
            return
        if h is not None:
            h.cancel()
        timer = loop.call_later(delay, on_timer)

    def handle(data: bytes, t_us: int, recv_mono: float):
        # the setpoint goes out first; the .tlog records (received, then sent, in that order
        # and with those stamps) and the statistics after it
        now = rel(t_us)
        if tlog is not None:
            pending.append((t_us, data))
        fire_due(core, now, emit)
        n0 = core.setpoints_sent
        sent_at[0] = None
        send_all(core.on_datagram(data, now))
        write_pending()
        if core.setpoints_sent != n0 and sent_at[0] is not None:
            stats.record(core.trace_phase, sent_at[0] - recv_mono, sent_at[1] - recv_mono, now)
        after()

    def on_datagram(data: bytes, addr, _now: float):
        handle(data, clock.wall_us(), _now)

    def on_timer():
        nonlocal timer
        timer = None
        fire_due(core, rel(clock.wall_us()), emit)      # nothing is due if it fired early
        write_pending()
        after()

    def on_signal(name):
        now = rel(clock.wall_us())
        fire_due(core, now, emit)
        send_all(core.request_stop(now, name))
        write_pending()
        after()

    if link is None:
        link = open_link(url)
    sock, fd = link.sock, link.fd
    link.sock = link.fd = None            # run_core owns (and closes) them from here
    if fd is not None:
        framer = StreamFramer()

        def on_readable():
            try:
                chunk = os.read(fd, 4096)
            except OSError:
                return
            t_us = clock.wall_us()
            recv_mono = clock.now()
            for frame in framer.feed(chunk):
                handle(frame, t_us, recv_mono)
        try:
            loop.add_reader(fd, on_readable)
        except BaseException:
            os.close(fd)
            raise
        serial_fd = fd
    else:
        ep = DatagramEndpoint.adopt(sock, on_datagram, clock.now, loop=loop,
                                    remote=None if url.kind == "udpin" else (url.host, url.port),
                                    adopt_peer=url.kind == "udpin")
    sigs = []
    drained: dict = {}
    if handle_signals:
        for sig, name in ((signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")):
            try:
                loop.add_signal_handler(sig, on_signal, name)
                sigs.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass
    try:
        if ready is not None:
            ready(ep)
        t0_us = clock.wall_us()
        stats.time_base_us = t0_us
        send_all(core.start(0.0))
        write_pending()
        after()
        code = await done
        if drain is not None:
            drained.update(await drain(ep) or {})
        return code
    finally:
        write_pending()                   # (what an exception left unwritten)
        if timer is not None:
            timer.cancel()
        for sig in sigs:
            loop.remove_signal_handler(sig)
        if ep is not None:
            stats.endpoint = {"received": ep.received, "read_wakeups": ep.wakeups, "sent": ep.sent,
                              "send_errors": ep.send_errors,
                              "last_error": repr(ep.last_error) if ep.last_error else None,
                              "kernel_drops": ep.kernel_drops(), **drained}
            ep.close()
        if serial_fd is not None:
            loop.remove_reader(serial_fd)
            os.close(serial_fd)


IN_USE_HINT = ("is another offboard run (or a ground station) on it? Stop it, or use another "
               "port, e.g. --connect udpin:127.0.0.1:14541 (PX4 SITL instance 1)")


@dataclass
class Link:
    """An opened link: a bound UDP socket or a serial port's file descriptor."""
    sock: Optional[object] = None
    fd: Optional[int] = None

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def open_link(url: ConnectionUrl) -> Link:
    """Open ``url``'s link now, before anything is written: bind its UDP port (refused if in
    use: :class:`~offboard.transport.endpoint.BindError`) or open its serial device
    (:class:`LinkOpenError` if it is missing or busy)."""
    if url.kind == "serial":
        return Link(fd=_open_serial(url))
    if url.kind == "udpin":
        return Link(sock=bind_udp_socket((url.host, url.port), IN_USE_HINT))
    local = "127.0.0.1" if url.host in ("127.0.0.1", "localhost") else "0.0.0.0"
    return Link(sock=bind_udp_socket((local, 0)))


class LinkOpenError(UsageError, OSError):
    """A serial device could not be opened (missing, busy, not permitted)."""


def _open_serial(url: ConnectionUrl) -> int:
    try:
        import serial  # (pyserial: pip install '.[serial]')
    except ImportError:
        raise UrlError(f"{url}: serial links need pyserial (pip install 'ann-tsmc-offboard[serial]')") from None
    try:
        port = serial.Serial(url.device, url.baud, timeout=0)
    except (OSError, ValueError) as exc:      # SerialException is an OSError
        errno_ = getattr(exc, "errno", None)
        reason = os.strerror(errno_) if errno_ else str(exc)
        raise LinkOpenError(f"cannot open serial device {url.device} ({url.baud} baud): {reason} "
                            f"(is the autopilot plugged in? its device is e.g. /dev/ttyACM0 or "
                            f"/dev/ttyUSB0)") from None
    fd = os.dup(port.fileno())
    port.close()
    os.set_blocking(fd, False)
    return fd
