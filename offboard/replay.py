"""Replaying a recorded flight through a sans-I/O core, and comparing what it sends.

A run directory's ``flight.tlog`` holds every packet the daemon received (stamped when it was
received) and sent. :func:`drive` feeds the received ones, in file order and with their
recorded times, into a core that has

* ``on_datagram(data, now) -> list[bytes]``: one received datagram at time ``now``;
* ``on_timer(now) -> list[bytes]``: a timer that fired at ``now``;
* ``next_deadline() -> float | None``: when it next wants ``on_timer``,

firing the core's timers at their deadlines in between (no sockets, no wall clock), and
collects what it sends. :func:`compare_outputs` then compares the setpoints the core produced
with the recorded ones, field by field and bit by bit, and the other outgoing frames by
payload.

Setpoints are matched by ``(message, time_boot_ms, k)``: the k-th setpoint carrying the
``time_boot_ms`` of a given position sample (each setpoint names the sample it was computed
from), so a resend or a missing setpoint does not shift every later comparison.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import Callable, Iterable, Optional, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from .logtools import SETPOINT_FIELDS, Record, frame_header, scan_tlog


class ReplayCore(Protocol):
    def on_datagram(self, data: bytes, now: float) -> list[bytes]: ...
    def on_timer(self, now: float) -> list[bytes]: ...
    def next_deadline(self) -> Optional[float]: ...


@dataclass
class Recording:
    """A tlog split by direction: ``incoming`` (what the core received) and ``outgoing``."""
    incoming: list[tuple[int, bytes]]
    outgoing: list[tuple[int, bytes]]
    noise_bytes: int = 0


def split_tlog(data: bytes, own: tuple[int, int]) -> Recording:
    """Records whose source is ``own`` = (sysid, compid) are outgoing; the rest incoming."""
    rec = Recording([], [])
    for item in scan_tlog(data):
        if not isinstance(item, Record):
            rec.noise_bytes += item.length
            continue
        hdr = frame_header(item.packet)
        if hdr is not None and (hdr[0], hdr[1]) == own:
            rec.outgoing.append((item.t_us, item.packet))
        else:
            rec.incoming.append((item.t_us, item.packet))
    return rec


def fire_due(core: ReplayCore, now: float, emit: Callable[[float, list[bytes]], None],
             max_calls: int = 1000) -> int:
    """Fire every timer due at or before ``now``, each at its own deadline, in order.

    This is the timer rule of both the live adapter and the replay: a timer fires at the
    time it asked for (not when the event loop got round to it), and before a datagram
    received after that time. A deadline that does not move after firing is fired once."""
    calls = 0
    last = None
    while calls < max_calls:
        d = core.next_deadline()
        if d is None or d > now or (last is not None and d <= last):
            break
        calls += 1
        last = d
        emit(d, core.on_timer(d))
    return calls


def drive(core: ReplayCore, incoming: Iterable[tuple[float, bytes]],
          until: Optional[float] = None,
          calls: Iterable[tuple[float, Callable[[float], list[bytes]]]] = ()
          ) -> list[tuple[float, bytes]]:
    """Feed (now, datagram) pairs in order, firing timers in between; returns (now, sent).

    ``calls``: (t, fn) of what the live adapter did besides datagrams and timers, e.g. a
    signal's ``core.request_stop``: ``fn(t)`` runs at ``t``, after the timers due by then
    (as the adapter's signal handler) and after the datagrams stamped up to ``t``."""
    out: list[tuple[float, bytes]] = []

    def emit(t: float, datagrams: list[bytes]) -> None:
        out.extend((t, b) for b in datagrams)

    pending = sorted(calls, key=lambda c: c[0])
    j = 0

    def call_up_to(t: float, inclusive: bool) -> None:
        nonlocal j
        while j < len(pending) and (pending[j][0] < t or (inclusive and pending[j][0] <= t)):
            tc, fn = pending[j]
            j += 1
            fire_due(core, tc, emit)
            emit(tc, fn(tc))

    for now, data in incoming:
        call_up_to(now, inclusive=False)
        fire_due(core, now, emit)
        emit(now, core.on_datagram(data, now))
    call_up_to(math.inf if until is None else until, inclusive=True)
    if until is not None:
        fire_due(core, until, emit, max_calls=10_000_000)
    return out


# ---------------------------------------------------------------------------- comparison
def setpoint_fields(m) -> dict[str, float]:
    name = m.get_type()
    d: dict[str, float] = {"target_system": m.target_system,
                           "target_component": m.target_component, "type_mask": m.type_mask}
    if name == "SET_ATTITUDE_TARGET":
        for i, q in enumerate(m.q):
            d[f"q{i}"] = q
        for k in ("body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust"):
            d[k] = getattr(m, k)
    else:
        for k in m.get_fieldnames():
            if k not in ("time_boot_ms", "target_system", "target_component", "type_mask"):
                d[k] = getattr(m, k)
    return d


def _decode_all(packets: Iterable[bytes]) -> list:
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for p in packets:
        try:
            out.append(mav.decode(bytearray(p)))
        except Exception:                     # pymavlink MAVError: count as undecodable
            out.append(None)
    return out


def _keyed_setpoints(msgs) -> dict:
    seen: dict = {}
    keyed: dict = {}
    for m in msgs:
        if m is None or m.get_type() not in SETPOINT_FIELDS:
            continue
        base = (m.get_type(), int(m.time_boot_ms))
        k = seen.get(base, 0)
        seen[base] = k + 1
        keyed[base + (k,)] = m
    return keyed


@dataclass
class FieldDiff:
    compared: int = 0
    differing: int = 0
    max_abs: float = 0.0
    sum_sq: float = 0.0
    at_time_boot_ms: Optional[int] = None

    @property
    def rms(self) -> float:
        return math.sqrt(self.sum_sq / self.compared) if self.compared else 0.0


@dataclass
class Comparison:
    setpoints_recorded: int = 0
    setpoints_replayed: int = 0
    matched: int = 0
    only_recorded: int = 0
    only_replayed: int = 0
    identical_setpoints: int = 0
    fields: dict[str, FieldDiff] = field(default_factory=dict)
    other_recorded: dict[str, int] = field(default_factory=dict)
    other_replayed: dict[str, int] = field(default_factory=dict)
    other_identical: bool = True
    first_difference: Optional[str] = None

    @property
    def bit_identical(self) -> bool:
        return (self.only_recorded == 0 and self.only_replayed == 0
                and self.identical_setpoints == self.matched and self.matched > 0)

    @property
    def max_abs_diff(self) -> float:
        return max((f.max_abs for f in self.fields.values()), default=0.0)

    def within(self, tolerance: float) -> bool:
        if self.only_recorded or self.only_replayed:
            return False
        if self.matched == 0:          # nothing to compare: equal only if neither sent any
            return self.setpoints_recorded == 0 and self.setpoints_replayed == 0
        return self.max_abs_diff <= tolerance

    def verdict(self, tolerance: float) -> str:
        if self.bit_identical:
            return "bit-identical"
        if self.only_recorded or self.only_replayed:
            return (f"{self.only_recorded} setpoints only in the recording, "
                    f"{self.only_replayed} only in the replay")
        if self.matched == 0:
            return "no setpoints, recorded or replayed"
        return (f"max |difference| {self.max_abs_diff:.6g} "
                + ("within" if self.within(tolerance) else "beyond") + f" tolerance {tolerance:g}")

    def report(self) -> str:
        lines = [f"setpoints: recorded {self.setpoints_recorded}, replayed {self.setpoints_replayed}, "
                 f"matched {self.matched} (by time_boot_ms), only recorded {self.only_recorded}, "
                 f"only replayed {self.only_replayed}, bit-identical {self.identical_setpoints}"]
        if self.bit_identical:
            lines.append("setpoints: bit-identical")
        else:
            lines.append(f"  {'field':18s} {'compared':>8s} {'differing':>9s} {'max_abs':>12s} "
                         f"{'rms':>12s}  at time_boot_ms")
            for name, f in self.fields.items():
                lines.append(f"  {name:18s} {f.compared:>8d} {f.differing:>9d} {f.max_abs:>12.6g} "
                             f"{f.rms:>12.6g}  {'' if f.at_time_boot_ms is None else f.at_time_boot_ms}")
            if self.first_difference:
                lines.append(f"first difference: {self.first_difference}")
        names = sorted(set(self.other_recorded) | set(self.other_replayed))
        other = ", ".join(f"{n} {self.other_recorded.get(n, 0)}/{self.other_replayed.get(n, 0)}"
                          for n in names)
        lines.append(f"other frames (recorded/replayed): {other or 'none'}; payloads "
                     f"{'identical' if self.other_identical else 'differ'}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        def pick(obj, names: str) -> dict:
            return {n: getattr(obj, n) for n in names.split()}
        return {**pick(self, "setpoints_recorded setpoints_replayed matched only_recorded "
                             "only_replayed identical_setpoints bit_identical max_abs_diff"),
                "fields": {k: pick(f, "compared differing max_abs rms at_time_boot_ms")
                           for k, f in self.fields.items()},
                **pick(self, "other_recorded other_replayed other_identical")}


def _payload(p: bytes) -> bytes:
    """msgid + seq + payload of a frame (not the flags, CRC or signature, which signing changes)."""
    hdr = frame_header(p)
    if p[0] == 0xFD:
        return bytes([p[4]]) + p[7:10] + p[10:10 + p[1]]
    return bytes([p[2], p[5]]) + p[6:6 + p[1]] if hdr else p


def compare_outputs(recorded: list[bytes], replayed: list[bytes]) -> Comparison:
    rec_msgs = _decode_all(recorded)
    rep_msgs = _decode_all(replayed)
    rec = _keyed_setpoints(rec_msgs)
    rep = _keyed_setpoints(rep_msgs)
    c = Comparison(setpoints_recorded=len(rec), setpoints_replayed=len(rep))
    for key in sorted(set(rec) | set(rep), key=lambda k: (k[1], k[0], k[2])):
        a, b = rec.get(key), rep.get(key)
        if a is None:
            c.only_replayed += 1
            c.first_difference = c.first_difference or f"{key[0]} of time_boot_ms {key[1]} only in the replay"
            continue
        if b is None:
            c.only_recorded += 1
            c.first_difference = c.first_difference or f"{key[0]} of time_boot_ms {key[1]} only in the recording"
            continue
        c.matched += 1
        fa, fb = setpoint_fields(a), setpoint_fields(b)
        same = True
        for name in fa:
            x, y = float(fa[name]), float(fb[name])
            f = c.fields.setdefault(name, FieldDiff())
            f.compared += 1
            if struct.pack("<f", x) == struct.pack("<f", y):          # as sent: float32
                continue
            same = False
            f.differing += 1
            d = abs(x - y) if math.isfinite(x) and math.isfinite(y) else math.inf
            f.sum_sq += d * d if math.isfinite(d) else 0.0
            if d > f.max_abs or f.at_time_boot_ms is None:
                f.max_abs = max(f.max_abs, d)
                f.at_time_boot_ms = key[1]
            if c.first_difference is None:
                c.first_difference = f"{name} at time_boot_ms {key[1]}: recorded {x!r}, replayed {y!r}"
        c.identical_setpoints += same

    def others(msgs, raw):
        counts: dict[str, int] = {}
        payloads = []
        for m, p in zip(msgs, raw):
            name = m.get_type() if m is not None else "UNDECODABLE"
            if name in SETPOINT_FIELDS:
                continue
            counts[name] = counts.get(name, 0) + 1
            payloads.append(_payload(p))
        return counts, payloads

    c.other_recorded, pa = others(rec_msgs, recorded)
    c.other_replayed, pb = others(rep_msgs, replayed)
    c.other_identical = pa == pb
    return c


# ---------------------------------------------------------------------------- the daemon
class ReplayError(ValueError):
    pass


@dataclass
class DaemonReplay:
    comparison: Comparison
    sent: list[tuple[float, bytes]]
    incoming: list[tuple[float, bytes]]
    span_s: float
    exit_code: Optional[int]
    reason: str
    core: object


def daemon_time_base(rec: Recording, time_base_us: Optional[int] = None) -> int:
    """The tlog stamp of the daemon's time 0 (``DaemonCore.start(0.0)``): ``time_base_us``
    from the run directory's metrics.json when known, else the first record if it is the
    daemon's own (with ``udpout`` the start heartbeat is sent and stamped then)."""
    if not rec.outgoing:
        raise ReplayError("the tlog holds no packet from the daemon's ids (wrong config?)")
    if time_base_us is not None:
        first = min(rec.outgoing[0][0], rec.incoming[0][0] if rec.incoming else rec.outgoing[0][0])
        if time_base_us > first:
            raise ReplayError(f"time base {time_base_us} is after the first record {first}")
        return int(time_base_us)
    t0 = rec.outgoing[0][0]
    if rec.incoming and rec.incoming[0][0] < t0:
        raise ReplayError("the daemon's start time is unknown: no metrics.json with "
                          "daemon.time_base_us beside the tlog, and its first record is not the "
                          "daemon's start heartbeat")
    return t0


def _recorded_daemon(tlog_path) -> Optional[dict]:
    """The ``daemon`` section of the metrics.json beside a run directory's tlog."""
    import json
    from pathlib import Path
    p = Path(tlog_path).with_name("metrics.json")
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text()).get("daemon", {})
    except (ValueError, AttributeError):
        return None
    return d if isinstance(d, dict) else None


def read_time_base(tlog_path) -> Optional[int]:
    """``daemon.time_base_us`` from the metrics.json beside a run directory's tlog."""
    v = (_recorded_daemon(tlog_path) or {}).get("time_base_us")
    return int(v) if isinstance(v, (int, float)) else None


@dataclass
class RecordedEnding:
    """How the recorded flight ended, from its metrics.json: exit code and reason, when the
    core was done (core time), and the stop requests (signals) it got, which the tlog does
    not hold."""
    exit_code: Optional[int]
    reason: str
    done_s: Optional[float]
    stop_requests: list[tuple[float, str]]


def read_recorded_ending(tlog_path) -> Optional[RecordedEnding]:
    d = _recorded_daemon(tlog_path)
    if d is None or "exit_code" not in d:
        return None
    done = (d.get("phases") or {}).get("done")
    stops = [(float(t), str(why)) for t, why in d.get("stop_requests") or []]
    return RecordedEnding(d.get("exit_code"), d.get("reason") or "",
                          float(done) if isinstance(done, (int, float)) else None, stops)


def replay_daemon_flight(cfg, data: bytes, signing_key: Optional[bytes] = None,
                         time_base_us: Optional[int] = None,
                         ending: Optional[RecordedEnding] = None) -> DaemonReplay:
    """Feed a daemon flight.tlog's received packets through a fresh ``DaemonCore(cfg)`` with
    the adapter's rules (time 0 = start; timers at their deadlines, before later datagrams).

    ``ending`` (:func:`read_recorded_ending`): the recorded stop requests are made again at
    their times, and the timers run at least to the time the recorded core was done (a lost
    link is declared by a timer after the last record)."""
    from .daemon import DaemonCore
    from .transport.codec import MavCodec
    own = (cfg.daemon.source_system, cfg.daemon.source_component)
    rec = split_tlog(data, own)
    t0 = daemon_time_base(rec, time_base_us)
    codec = MavCodec(*own)
    if signing_key is not None:
        codec.setup_signing(signing_key, now_us=t0, require_signing=True)
    core = DaemonCore(cfg, codec=codec)
    incoming = [((t - t0) / 1e6, d) for t, d in rec.incoming]
    last = max([t for t, _ in rec.incoming] + [t for t, _ in rec.outgoing])
    sent = [(0.0, b) for b in core.start(0.0)]
    until = (last - t0) / 1e6
    calls = []
    if ending is not None:
        if ending.done_s is not None:
            until = max(until, ending.done_s)
        calls = [(t, (lambda why: lambda now: core.request_stop(now, why))(why))
                 for t, why in ending.stop_requests]
    sent += drive(core, incoming, until=until, calls=calls)
    if incoming and rec.outgoing[0][0] > rec.incoming[0][0]:
        # listening (udpin): nothing could be sent before the peer was heard
        sent = [(t, b) for t, b in sent if t >= incoming[0][0]]
    c = compare_outputs([p for _, p in rec.outgoing], [p for _, p in sent])
    return DaemonReplay(c, sent, incoming, (last - t0) / 1e6, core.exit_code, core.reason, core)
