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
import os
import signal
import statistics
import time
from dataclasses import dataclass
from typing import Callable, Optional

from .transport.clock import MonotonicClock
from .transport.endpoint import DatagramEndpoint


class UrlError(ValueError):
    pass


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
            if len(b) < 3:
                break
            n = (12 + b[1] + (13 if b[2] & 1 else 0)) if b[0] == 0xFD else 8 + b[1]
            if len(b) < n:
                break
            out.append(bytes(b[:n]))
            del b[:n]
        return out


class LoopStats:
    """Real-time figures of the loop, measured by the adapter (never fed back to the core)."""

    def __init__(self, record_cpu: bool = False):
        self.latency_s: list[float] = []       # receipt of a sample -> sendto of its setpoint
        self.latency_return_s: list[float] = []  # ... -> return from that sendto
        self.cpu_user_s: list[float] = []
        self.sample_recv_s: list[float] = []   # receipt times of the samples that got a setpoint
        self.phase: list[int] = []
        self.record_cpu = record_cpu
        self.cpu_s: list[float] = []           # process CPU time at each setpoint
        self.time_base_us: Optional[int] = None  # .tlog stamp of the core's time 0 (replay)
        self.endpoint: dict = {}

    def summary(self, phases: Optional[set] = None) -> dict:
        idx = [i for i, p in enumerate(self.phase) if phases is None or p in phases]
        lat = sorted(self.latency_s[i] for i in idx)
        t = [self.sample_recv_s[i] for i in idx]
        out = {"setpoints": len(idx)}
        if len(t) >= 2:
            per = [b - a for a, b in zip(t, t[1:])]
            span = t[-1] - t[0]
            out["achieved_rate_hz"] = (len(t) - 1) / span if span > 0 else None
            out["period_mean_ms"] = statistics.fmean(per) * 1e3
            out["period_jitter_ms"] = statistics.pstdev(per) * 1e3
        else:
            out["achieved_rate_hz"] = out["period_mean_ms"] = out["period_jitter_ms"] = None
        if self.record_cpu and len(idx) >= 2:
            c = [self.cpu_s[i] for i in idx]
            u = [self.cpu_user_s[i] for i in idx]
            span = t[-1] - t[0]
            out["cpu_frac_one_core"] = (c[-1] - c[0]) / span if span > 0 else None
            out["cpu_user_frac_one_core"] = (u[-1] - u[0]) / span if span > 0 else None
        lr = sorted(self.latency_return_s[i] for i in idx)
        out["latency_incl_sendto_p50_ms"] = _pct(lr, 50) * 1e3 if lr else None
        out["latency_incl_sendto_p99_ms"] = _pct(lr, 99) * 1e3 if lr else None
        if lat:
            out["latency_p50_ms"] = _pct(lat, 50) * 1e3
            out["latency_p99_ms"] = _pct(lat, 99) * 1e3
            out["latency_max_ms"] = lat[-1] * 1e3
        else:
            out["latency_p50_ms"] = out["latency_p99_ms"] = out["latency_max_ms"] = None
        return out


def _pct(sorted_vals, p):
    k = (len(sorted_vals) - 1) * p / 100.0
    lo = int(k)
    hi = min(lo + 1, len(sorted_vals) - 1)
    return sorted_vals[lo] + (sorted_vals[hi] - sorted_vals[lo]) * (k - lo)


async def run_core(core, url: ConnectionUrl, *, tlog=None, clock=None,
                   stats: Optional[LoopStats] = None, ready: Optional[Callable] = None,
                   handle_signals: bool = True) -> int:
    """Run ``core`` on ``url`` until it is done; returns its exit code.

    Replayable time: the core's time is ``(t_us - time_base_us) / 1e6`` where ``t_us`` is the
    .tlog stamp of the received record (one clock reading serves both) and ``time_base_us``
    the stamp of ``core.start(0.0)`` (kept in ``stats.time_base_us``, written to
    metrics.json); timers fire at the deadline they asked for and before any datagram
    received after it (:func:`offboard.replay.fire_due`), so ``offboard replay`` can feed the
    same calls to a fresh core."""
    from .replay import fire_due
    clock = clock or MonotonicClock()
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    timer = [None]
    stats = stats if stats is not None else LoopStats()
    ep_holder: dict = {}
    t0_us = 0              # set when the core starts (below), before any datagram is handled

    def rel(t_us: int) -> float:
        return (t_us - t0_us) / 1e6

    sent_at: list = [None, None]   # the last SET_ATTITUDE_TARGET: handed to sendto, returned
    pending: list = []     # .tlog records of one handled datagram, written once all is sent

    def send_all(datagrams):
        ep = ep_holder.get("ep")
        fd = ep_holder.get("serial")
        for d in datagrams:
            t = clock.now()
            if ep is not None:
                ok = ep.sendto(d)
            elif fd is not None:
                os.write(fd, d)
                ok = True
            else:
                continue
            if d[0] == 0xFD and d[7] == 82 and not (d[8] or d[9]):    # SET_ATTITUDE_TARGET
                sent_at[0] = t
                sent_at[1] = clock.now()
            if ok and tlog is not None:
                pending.append((clock.wall_us(), d))

    def write_pending():
        if pending:
            w = tlog.write
            for t_us, d in pending:
                w(t_us, d)
            pending.clear()

    def emit(_t, datagrams):
        send_all(datagrams)

    def after(now_in: Optional[float]):
        if core.done:
            if not done.done():
                done.set_result(core.exit_code)
            return
        dl = core.next_deadline()
        if dl is None:
            return
        delay = max(0.0, dl - rel(clock.wall_us()))
        h = timer[0]
        # keep a timer that fires no later than needed (firing early costs one idle call);
        # re-arming on every datagram would churn the event loop's heap
        if h is not None and not h.cancelled() and h.when() <= loop.time() + delay + 1e-6:
            return
        if h is not None:
            h.cancel()
        timer[0] = loop.call_later(delay, on_timer)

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
        if tlog is not None:
            write_pending()
        if core.setpoints_sent != n0 and sent_at[0] is not None:
            stats.latency_s.append(sent_at[0] - recv_mono)
            stats.latency_return_s.append(sent_at[1] - recv_mono)
            stats.sample_recv_s.append(now)
            stats.phase.append(core.trace[-1][2] if core.trace else -1)
            if stats.record_cpu:
                t = os.times()
                stats.cpu_s.append(t.user + t.system)
                stats.cpu_user_s.append(t.user)
        after(now)

    def on_datagram(data: bytes, addr, _now: float):
        handle(data, clock.wall_us(), _now)

    def on_timer():
        timer[0] = None
        now = rel(clock.wall_us())
        fire_due(core, now, emit)          # nothing is due if it fired early
        if tlog is not None:
            write_pending()
        after(now)

    def on_signal(name):
        now = rel(clock.wall_us())
        fire_due(core, now, emit)
        send_all(core.request_stop(now, name))
        if tlog is not None:
            write_pending()
        after(None)

    if url.kind == "serial":
        fd = _open_serial(url)
        ep_holder["serial"] = fd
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
        loop.add_reader(fd, on_readable)
    elif url.kind == "udpin":
        ep_holder["ep"] = await DatagramEndpoint.open((url.host, url.port), on_datagram, clock.now,
                                                      remote=None, adopt_peer=True)
    else:
        ep_holder["ep"] = await DatagramEndpoint.open(("0.0.0.0" if url.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0),
                                                      on_datagram, clock.now,
                                                      remote=(url.host, url.port), adopt_peer=False)
    sigs = []
    if handle_signals:
        for sig, name in ((signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")):
            try:
                loop.add_signal_handler(sig, on_signal, name)
                sigs.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass
    try:
        if ready is not None:
            ready(ep_holder.get("ep"))
        t0_us = clock.wall_us()
        stats.time_base_us = t0_us
        send_all(core.start(0.0))
        if tlog is not None:
            write_pending()
        after(None)
        return await done
    finally:
        if tlog is not None:
            write_pending()               # (what an exception left unwritten)
        ep = ep_holder.get("ep")
        if ep is not None:
            stats.endpoint = {"received": ep.received, "read_wakeups": ep.wakeups, "sent": ep.sent,
                              "send_errors": ep.send_errors,
                              "last_error": repr(ep.last_error) if ep.last_error else None}
        if timer[0] is not None:
            timer[0].cancel()
        for sig in sigs:
            loop.remove_signal_handler(sig)
        if "ep" in ep_holder:
            ep_holder["ep"].close()
        if "serial" in ep_holder:
            loop.remove_reader(ep_holder["serial"])
            os.close(ep_holder["serial"])


def _open_serial(url: ConnectionUrl) -> int:
    try:
        import serial  # noqa: F401  (pyserial: pip install '.[serial]')
    except ImportError:
        raise UrlError(f"{url}: serial links need pyserial (pip install 'ann-tsmc-offboard[serial]')") from None
    import serial as _s
    port = _s.Serial(url.device, url.baud, timeout=0)
    fd = os.dup(port.fileno())
    port.close()
    os.set_blocking(fd, False)
    return fd
