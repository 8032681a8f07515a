"""The replay driver and the setpoint comparison, on a toy sans-I/O core (no daemon): a core
recorded live at irregular times replays bit-identically, and a changed gain is reported."""

from __future__ import annotations

import math
import random

import pytest

from offboard.replay import Recording, compare_outputs, drive, split_tlog
from offboard.transport.codec import MavCodec
from offboard.transport.tlog import TlogWriter

EPOCH_US = 1_700_000_000_000_000


class ToyCore:
    """Sends a heartbeat every second and, per LOCAL_POSITION_NED, a setpoint whose thrust is
    0.5 - gain * z; its sequence numbers depend on the order of everything it sent."""

    def __init__(self, gain: float):
        self.codec = MavCodec(1, 191)
        self.gain = gain
        self.next_hb = None

    def _hb(self, now):
        self.next_hb = now + 1.0
        return [self.codec.encode(self.codec.mav.heartbeat_encode(18, 8, 0, 0, 4))]

    def on_datagram(self, data, now):
        out = [] if self.next_hb is not None else self._hb(now)
        for m in self.codec.decode(data):
            if m.get_type() == "LOCAL_POSITION_NED":
                thrust = min(1.0, max(0.0, 0.5 - self.gain * m.z))
                out.append(self.codec.encode(self.codec.mav.set_attitude_target_encode(
                    m.time_boot_ms, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, thrust)))
        return out

    def on_timer(self, now):
        return self._hb(now) if self.next_hb is not None and now >= self.next_hb else []

    def next_deadline(self):
        return self.next_hb


def record_live(path, gain=0.1, n=300, seed=1):
    """A 'live' run: vehicle packets at jittered times, timers fired exactly at deadlines."""
    rng = random.Random(seed)
    veh = MavCodec(1, 1)
    core = ToyCore(gain)
    t = 0.0
    with TlogWriter(path) as w:
        for i in range(n):
            t += 0.01 + rng.uniform(0, 0.004)
            while core.next_deadline() is not None and core.next_deadline() <= t:
                d = core.next_deadline()
                for b in core.on_timer(d):
                    w.write(EPOCH_US + round(d * 1e6), b)
            z = -1.0 - 0.5 * math.sin(i / 30)
            pkt = veh.encode(veh.mav.local_position_ned_encode(i * 10, 0, 0, z, 0, 0, 0))
            if i % 50 == 0:
                pkt += veh.encode(veh.mav.heartbeat_encode(2, 12, 1, 0x60000, 3, 3))
            tu = EPOCH_US + round(t * 1e6)
            w.write(tu, pkt[:pkt[1] + 12])
            if len(pkt) > pkt[1] + 12:
                w.write(tu, pkt[pkt[1] + 12:])
            for b in core.on_datagram(pkt, t):
                w.write(tu, b)


def to_now(t_us):
    return (t_us - EPOCH_US) / 1e6


def test_recorded_toy_replays_bit_identically(tmp_path):
    path = tmp_path / "toy.tlog"
    record_live(path)
    rec = split_tlog(path.read_bytes(), own=(1, 191))
    assert len(rec.outgoing) == 300 + 4 and len(rec.incoming) == 300 + 6
    # one tlog record per frame: feed each incoming record as its own datagram
    sent = drive(ToyCore(0.1), [(to_now(t), d) for t, d in rec.incoming])
    c = compare_outputs([p for _, p in rec.outgoing], [p for _, p in sent])
    assert c.bit_identical, c.report()
    assert c.matched == 300 and c.other_identical and c.within(0.0)
    assert "bit-identical" in c.report()


def test_changed_gain_is_reported_per_field(tmp_path):
    path = tmp_path / "toy.tlog"
    record_live(path, gain=0.1)
    rec = split_tlog(path.read_bytes(), own=(1, 191))
    sent = drive(ToyCore(0.12), [(to_now(t), d) for t, d in rec.incoming])
    c = compare_outputs([p for _, p in rec.outgoing], [p for _, p in sent])
    assert not c.bit_identical
    assert c.matched == 300 and c.only_recorded == 0 and c.only_replayed == 0
    th = c.fields["thrust"]
    # |dz| * 0.02 with |z| in 0.5..1.5: differences up to 0.03 in float32
    assert th.differing == 300 and th.max_abs == pytest.approx(0.03, abs=1e-3)
    assert c.fields["q0"].differing == 0
    assert not c.within(0.01) and c.within(0.05)
    rep = c.report()
    assert "thrust" in rep and "first difference: thrust at time_boot_ms 0" in rep


def test_missing_and_extra_setpoints_counted():
    a, b = MavCodec(1, 191), MavCodec(1, 191)
    rec = [a.encode(a.mav.set_attitude_target_encode(t, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
           for t in (10, 20, 30)]
    rep = [b.encode(b.mav.set_attitude_target_encode(t, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
           for t in (10, 30, 40)]
    c = compare_outputs(rec, rep)
    assert (c.matched, c.only_recorded, c.only_replayed, c.identical_setpoints) == (2, 1, 1, 2)
    assert not c.bit_identical and not c.within(1.0)


def test_drive_fires_timers_in_between_and_until():
    core = ToyCore(0.1)
    out = drive(core, [(0.0, b"")], until=3.5)
    # the first heartbeat at 0, then timers at 1, 2, 3
    assert [t for t, _ in out] == [0.0, 1.0, 2.0, 3.0]


def test_split_by_source():
    a, v = MavCodec(7, 191), MavCodec(1, 1)
    data = b"".join((EPOCH_US + i).to_bytes(8, "big") + p for i, p in enumerate([
        a.encode(a.mav.heartbeat_encode(18, 8, 0, 0, 4)),
        v.encode(v.mav.heartbeat_encode(2, 12, 1, 0, 3))]))
    r = split_tlog(data + b"\0" * 5, own=(7, 191))
    assert isinstance(r, Recording)
    assert len(r.outgoing) == 1 and len(r.incoming) == 1 and r.noise_bytes == 5


def test_daemon_timers_fire_at_their_exact_deadlines():
    """Fired at exactly the deadline it asked for (the adapter's and the replay's rule), the
    core must act: (h + 3.0) - h < 3.0 in floating point for h = 6.981955, so a check written
    as ``now - last >= 3.0`` would leave the deadline due for ever and block every later timer."""
    from pathlib import Path

    from offboard.config import load_config
    from offboard.daemon import DaemonCore
    from offboard.replay import fire_due
    h = 6.981955
    assert (h + 3.0) - h < 3.0
    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "flight.yaml")
    core = DaemonCore(cfg)
    core.start(0.0)
    v = MavCodec(1, 1)
    core.on_datagram(v.encode(v.mav.heartbeat_encode(2, 12, 29, 0x03040000, 3, 3)), h)
    fire_due(core, h + 10.0, lambda t, d: None, max_calls=100)
    assert core.session.link_lost or core.done


def test_no_setpoints_on_either_side_is_a_match_and_says_so():
    """A flight that ended before its stream began (no heartbeat, refused at once) sent no
    setpoint; its replay sending none either is no difference (before: exit 1 with "max
    |difference| 0 beyond tolerance 0")."""
    c = compare_outputs([], [])
    assert c.within(0.0) and c.verdict(0.0) == "no setpoints, recorded or replayed"
    a = MavCodec(1, 191)
    one = [a.encode(a.mav.set_attitude_target_encode(10, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))]
    c = compare_outputs(one, [])
    assert not c.within(1.0)
    assert c.verdict(1.0) == "1 setpoints only in the recording, 0 only in the replay"


def test_drive_makes_calls_at_their_times_after_due_timers():
    core = ToyCore(0.1)
    seen = []

    def stop(t):
        seen.append((t, core.next_deadline()))
        return [b"stop"]
    out = drive(core, [(0.0, b""), (2.5, b"")], until=3.5, calls=[(1.5, stop), (2.5, stop)])
    # the timer due at 1 fired before the call at 1.5; the call at 2.5 comes after the
    # datagram stamped 2.5 (and after the timer at 2)
    assert [t for t, _ in out] == [0.0, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert seen == [(1.5, 2.0), (2.5, 3.0)]
    assert [d for _, d in out].count(b"stop") == 2
