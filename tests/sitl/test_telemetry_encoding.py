"""The SITL's own telemetry encoder against pymavlink (the same bytes, message by message), and
STATUSTEXT in PX4's chunks (mavlink/streams/STATUSTEXT.hpp, PX4 v1.13+)."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M
from pymavlink.dialects.v20 import development as D

from offboard.transport.codec import MavCodec
from plant_sitl import streams
from plant_sitl.framing import FastEncoder
from plant_sitl.links import STATUSTEXT_MAX_CHARS
from plant_sitl.streams import (AUTOPILOT_VERSION, GPS_GLOBAL_ORIGIN, ONBOARD_RATES_HZ,
                                POSITION_TARGET_GLOBAL_INT, WHEN_AVAILABLE)

from .harness import Harness

OFFBOARD_REFUSED = "Switching to Offboard is currently not available: no offboard signal"


def _reference(cls, values):
    """pymavlink's own frame of the same message (its ``xxx_encode`` fills the extensions);
    messages its common dialect lacks (CURRENT_MODE) from its development dialect."""
    codec = MavCodec(1, 1)
    name = cls.msgname.lower() + "_encode"
    if not hasattr(codec.mav, name):
        return codec.encode(getattr(D.MAVLink(None, 1, 1), name)(*values))
    return codec.encode(getattr(codec.mav, name)(*values))


@pytest.fixture(scope="module")
def flying():
    h = Harness(keep=set())
    fly = lambda h: h.attitude(h.hover_thrust(1.0))
    h.run(4.5)
    h.run(5.0, each=fly)
    h.arm()
    h.set_mode(6, 0, base=129)
    h.run(7.0, each=fly)
    assert h.srv.ap.armed and h.srv.vehicle.x[2] > 0.3      # airborne: non-trivial values
    return h


@pytest.mark.parametrize("mid", sorted(set(ONBOARD_RATES_HZ) | {AUTOPILOT_VERSION}))
def test_every_built_message_encodes_as_pymavlink(flying, mid):
    h = flying
    link = h.srv.links["offboard"]
    link.sent_once.discard(GPS_GLOBAL_ORIGIN)
    built = streams.message(h.srv, mid, link)
    if mid == POSITION_TARGET_GLOBAL_INT:           # OFFBOARD: no navigator setpoint, as PX4
        assert built is None and mid in WHEN_AVAILABLE
        return
    enc = FastEncoder(MavCodec(1, 1))
    if built.__class__ is tuple:
        cls, values = built
        ours = enc.encode_values(cls, values)
        assert ours == _reference(cls, values)
    else:
        ours = enc.encode(built)
        assert ours == MavCodec(1, 1).encode(built)
    dec = MavCodec(245, 191)
    if not hasattr(dec.mav, built[0].msgname.lower() + "_encode" if built.__class__ is tuple
                   else "heartbeat_encode"):
        m = D.MAVLink(None).decode(bytearray(ours))
    else:
        (m,) = dec.decode(ours)
    assert m.get_msgId() == mid


def test_encoder_truncation_sequence_and_counters():
    codec = MavCodec(7, 9)
    enc = FastEncoder(codec)
    ref = MavCodec(7, 9)
    cases = [
        (M.MAVLink_extended_sys_state_message, (0, 0)),            # all-zero payload: 1 byte left
        (M.MAVLink_attitude_quaternion_message,                     # extension left out
         (5, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3)),
        (M.MAVLink_attitude_quaternion_message,                     # ... and given
         (5, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, (0.5, 0.0, 0.0, 0.0))),
        (M.MAVLink_statustext_message, (4, b"x" * 50, 3, 1)),
        (M.MAVLink_position_target_local_ned_message,
         (9, 1, 0x0DFF) + (math.nan,) * 11),
    ]
    for i in range(300):                                        # the sequence number wraps
        cls, values = cases[i % len(cases)]
        ours = enc.encode_values(cls, values)
        theirs = ref.encode(getattr(ref.mav, cls.msgname.lower() + "_encode")(*values))
        assert ours == theirs, (i, cls.msgname)
    assert codec.mav.seq == ref.mav.seq == 300 % 256
    assert codec.counters.sent_frames == 300
    assert codec.counters.sent_bytes == ref.counters.sent_bytes


def test_statustext_chunks_as_px4():
    h = Harness(keep={"STATUSTEXT"})
    h.run(1.0)
    h.arm()                                              # refused after boot: a short text
    h.run(4.5)
    h.arm()                                              # accepted in Hold: a short text
    h.set_mode(6, 0, base=129)                           # armed, no setpoint: the long refusal
    h.srv.ap._event(h.t, 4, "Z" * 200)                   # longer than PX4's log text
    h.run(4.52)
    for link in ("offboard", "gcs"):                     # both links, each its own ids
        msgs = [r.msg for r in h.of("STATUSTEXT", link=link)]
        by_id: dict[int, list] = {}
        for m in msgs:
            by_id.setdefault(m.id, []).append(m)
        ids = sorted(by_id)
        assert ids == list(range(len(ids))), ids         # PX4: one id per message, from 0
        texts = {}
        for sid, chunks in by_id.items():
            assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
            assert len({c.severity for c in chunks}) == 1
            assert all(len(c.text) == 50 for c in chunks[:-1])
            texts[sid] = "".join(c.text for c in chunks)
        assert texts[0].startswith("Arming denied") and len(by_id[0]) == 1
        assert texts[1] == "Armed by external command" and len(by_id[1]) == 1
        assert texts[2] == OFFBOARD_REFUSED and len(by_id[2]) == 2
        assert by_id[2][1].text == OFFBOARD_REFUSED[50:]
        assert texts[3] == "Z" * STATUSTEXT_MAX_CHARS and len(by_id[3]) == 3
        assert len(ids) == 4
    # the daemon's session joins the chunks back (ids > 0), from the raw frames
    from offboard.link import MavlinkSession, SessionConfig, StatusText
    session = MavlinkSession(MavCodec(245, 191), SessionConfig())
    h2 = Harness(keep=set())
    srv, cli = h2.srv, h2.cli["offboard"]
    got = []

    def feed():
        for link, b in srv.pop_out():
            if link == "offboard":
                got.extend(e.text for e in session.receive_datagram(b, srv.t_s)
                           if isinstance(e, StatusText))
    for _ in range(450):
        srv.run_steps(10)
        feed()
    srv.receive("offboard", cli.encode(cli.mav.command_long_encode(1, 1, 400, 0, 1.0, *[math.nan] * 6)))
    srv.receive("offboard", cli.encode(cli.mav.command_long_encode(1, 1, 176, 0, 129.0, 6.0, 0.0,
                                                                   *[math.nan] * 4)))
    feed()
    assert got == ["Armed by external command", OFFBOARD_REFUSED]
