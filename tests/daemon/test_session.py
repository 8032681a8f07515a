"""The sans-I/O session and the offboard state machine: bytes and times in, events out."""

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from offboard import px4_modes
from offboard.link import (Armed, CommandResult, Disarmed, HeartbeatSeen, LinkLost, LinkRegained,
                           MavlinkSession, Message, ModeChanged, OffboardError, OffboardState,
                           OffboardStateMachine, SessionConfig, StatusText)
from offboard.transport.codec import MavCodec


class Px4Side:
    def __init__(self, sysid=1, compid=1):
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = mavlink2.MAVLink(None)

    def pack(self, msg):
        b = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return b

    def hb(self, mode=px4_modes.HOLD, armed=False, autopilot=12):
        return self.pack(self.mav.heartbeat_encode(2, autopilot, 1 | (128 if armed else 0),
                                                   mode.custom_mode, 3))

    def ack(self, cmd, result, ts=1, tc=191):
        return self.pack(self.mav.command_ack_encode(cmd, result, 0, 0, ts, tc))

    def decode(self, data):
        return self.rx.parse_buffer(data) or []


def session():
    return MavlinkSession(MavCodec(1, 191), SessionConfig())


def test_own_heartbeat_is_an_onboard_controller_at_1hz():
    s, px4 = session(), Px4Side()
    out = s.datagrams_to_send(0.0)
    (m,) = px4.decode(out[0])
    assert (m.get_type(), m.type, m.autopilot, m.get_srcComponent()) == ("HEARTBEAT", 18, 8, 191)
    assert s.next_deadline() == pytest.approx(1.0)
    s.handle_timer(0.5)
    assert s.datagrams_to_send(0.5) == []
    s.handle_timer(1.0)
    assert len(s.datagrams_to_send(1.0)) == 1


def test_heartbeat_events_mode_arming_and_link_loss():
    s, px4 = session(), Px4Side()
    s.datagrams_to_send(0.0)
    ev = s.receive_datagram(px4.hb(), 0.1)
    assert isinstance(ev[0], HeartbeatSeen) and ev[0].first and ev[0].mode == px4_modes.HOLD
    ev = s.receive_datagram(px4.hb(px4_modes.OFFBOARD, armed=True), 1.1)
    kinds = [type(e) for e in ev]
    assert kinds == [HeartbeatSeen, ModeChanged, Armed]
    assert ev[1].old == px4_modes.HOLD and ev[1].new == px4_modes.OFFBOARD
    # the heartbeat is due at 2.1 and missing from then: lost 3 s later, at 5.1
    assert not any(isinstance(e, LinkLost) for e in s.handle_timer(5.0))
    assert s.next_deadline() == pytest.approx(5.1)
    lost = [e for e in s.handle_timer(5.2) if isinstance(e, LinkLost)]
    assert len(lost) == 1 and lost[0].silent_s == pytest.approx(4.1)
    assert not any(isinstance(e, LinkLost) for e in s.handle_timer(9.0))   # once
    ev = s.receive_datagram(px4.hb(px4_modes.LAND, armed=False), 9.5)
    assert [type(e) for e in ev] == [LinkRegained, HeartbeatSeen, ModeChanged, Disarmed]


def test_two_lost_heartbeats_in_a_row_do_not_lose_the_link():
    """At 1 Hz, losing two heartbeats makes a 3 s gap: the heartbeat has then been missing
    for 2 s only (it was due 1 s after the last), under link_lost_s = 3 s."""
    s, px4 = session(), Px4Side()
    s.receive_datagram(px4.hb(), 0.0)
    assert not any(isinstance(e, LinkLost) for e in s.handle_timer(3.0 + 0.02))
    assert not any(isinstance(e, LinkLost) for e in s.receive_datagram(px4.hb(), 3.02))
    assert not any(isinstance(e, LinkLost) for e in s.handle_timer(7.0))   # 3 lost: not yet
    assert [type(e) for e in s.handle_timer(7.02)].count(LinkLost) == 1   # missing 3 s since 4.02


def test_ignores_other_components_and_other_companions():
    s = session()
    ev = s.receive_datagram(Px4Side(1, 154).hb(), 0.0)            # a camera
    ev += s.receive_datagram(Px4Side(2, 1).hb(autopilot=8), 0.0)  # not an autopilot
    assert ev == [] and s.target_system == 0
    s.receive_datagram(Px4Side(3, 1).hb(), 0.1)
    assert s.target_system == 3
    assert s.receive_datagram(Px4Side(1, 1).hb(), 0.2) == []       # another system


def test_command_retry_with_backoff_then_timeout():
    s, px4 = session(), Px4Side()
    s.receive_datagram(px4.hb(), 0.0)
    s.datagrams_to_send(0.0)
    s.send_command(400, [1], 0.0, timeout_s=0.5, retries=2, backoff=2.0)
    sent = [px4.decode(d)[0] for d in s.datagrams_to_send(0.0)]
    assert sent[0].command == 400 and sent[0].confirmation == 0 and math.isnan(sent[0].param7)
    times = []
    t = 0.0
    results = []
    while t < 5.0:
        t = round(t + 0.05, 3)
        for e in s.handle_timer(t):
            if isinstance(e, CommandResult):
                results.append((t, e))
        for d in s.datagrams_to_send(t):
            m = px4.decode(d)[0]
            if m.get_type() == "COMMAND_LONG":
                times.append((t, m.confirmation))
    assert times == [(0.5, 1), (1.5, 2)]         # 0.5 s, then 1.0 s
    assert len(results) == 1 and results[0][0] == 3.5 and results[0][1].result is None
    assert results[0][1].attempts == 3


def test_do_set_mode_verdict_is_last_ack_in_window_and_duplicates_ignored():
    s, px4 = session(), Px4Side()
    s.receive_datagram(px4.hb(), 0.0)
    s.send_command(176, [1, 6, 0], 0.0, verdict_window_s=0.3)
    assert s.receive_datagram(px4.ack(176, 0), 0.01) == []
    assert s.receive_datagram(px4.ack(176, 1), 0.02) == []
    assert s.handle_timer(0.2) == []
    (res,) = s.handle_timer(0.31)
    assert res.result == 1 and res.acks == (0, 1) and not res.accepted
    assert s.receive_datagram(px4.ack(176, 0), 0.4) == []            # late duplicate
    assert s.duplicate_acks == 1


def test_ack_for_someone_else_is_ignored_and_zero_window_is_immediate():
    s, px4 = session(), Px4Side()
    s.receive_datagram(px4.hb(), 0.0)
    s.send_command(400, [1], 0.0)
    assert s.receive_datagram(px4.ack(400, 0, ts=245, tc=190), 0.01) == []
    assert s.stray_acks == 1
    (res,) = s.receive_datagram(px4.ack(400, 0, ts=0, tc=0), 0.02)
    assert isinstance(res, CommandResult) and res.accepted


def test_statustext_and_telemetry_events():
    s, px4 = session(), Px4Side()
    s.receive_datagram(px4.hb(), 0.0)
    (st,) = s.receive_datagram(px4.pack(px4.mav.statustext_encode(4, b"Arming denied: x")), 0.1)
    assert isinstance(st, StatusText) and st.text == "Arming denied: x"
    long = "Switching to Offboard is currently not available: no offboard signal"
    a, b = long[:50], long[50:]
    assert s.receive_datagram(px4.pack(px4.mav.statustext_encode(2, a.encode(), 7, 0)), 0.1) == []
    (st,) = s.receive_datagram(px4.pack(px4.mav.statustext_encode(2, b.encode(), 7, 1)), 0.1)
    assert st.text == long and st.severity == 2
    (m,) = s.receive_datagram(px4.pack(px4.mav.local_position_ned_encode(10, 1, 2, 3, 0, 0, 0)), 0.1)
    assert isinstance(m, Message) and m.msg.x == 1


def test_offboard_state_machine():
    sm = OffboardStateMachine(prime_s=1.0)
    with pytest.raises(OffboardError, match="IDLE"):
        sm.request(0.0)
    sm.setpoint_sent(10.0)
    sm.setpoint_sent(10.5)
    assert sm.state is OffboardState.IDLE
    sm.setpoint_sent(11.0)
    assert sm.state is OffboardState.PRIMED
    sm.request(0.0)
    assert sm.on_mode(px4_modes.HOLD) is OffboardState.REQUESTED
    sm.refused()
    assert sm.state is OffboardState.PRIMED
    sm.request(1.0)
    assert sm.on_mode(px4_modes.OFFBOARD) is OffboardState.ACTIVE
    assert sm.on_mode(px4_modes.OFFBOARD) is OffboardState.ACTIVE
    assert sm.on_mode(px4_modes.POSCTL) is OffboardState.LOST and sm.lost_to == px4_modes.POSCTL
    sm2 = OffboardStateMachine(0.0)
    sm2.setpoint_sent(0.0)
    sm2.request(0.0)
    sm2.on_mode(px4_modes.OFFBOARD)
    sm2.release()
    assert sm2.on_mode(px4_modes.LAND) is OffboardState.RELEASED
