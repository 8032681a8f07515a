"""100,000 random, truncated and mutated datagrams through the SITL's sans-I/O receive path
while it flies: it never crashes, keeps flying and answering, refuses what is invalid, and the
named counters account for every datagram and every byte."""
import math
import random
import struct

from offboard.transport.codec import MavCodec

from .harness import NAN, Harness

N = 100_000
SPECIAL = [NAN, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1e-45, 1.0, -1.0, 0.5, 21196.0]


def _rf(rng):
    return rng.choice(SPECIAL) if rng.random() < 0.5 else rng.uniform(-1e4, 1e4)


def _valid_frames(codec, rng):
    """Well-formed frames with hostile field values (the 'mutations of valid frames' that pass
    the CRC and reach the handlers)."""
    mav = codec.mav
    k = rng.randrange(9)
    foreign = rng.random() < 0.7
    ts = rng.choice([77, 0, 255]) if foreign else 1
    if k == 0:
        q = [_rf(rng) for _ in range(4)] if rng.random() < 0.7 else [1.0, 0.0, 0.0, 0.0]
        return mav.set_attitude_target_encode(rng.randrange(2**32), 1, 1, rng.randrange(256), q,
                                              _rf(rng), _rf(rng), _rf(rng), _rf(rng))
    if k == 1:
        return mav.set_position_target_local_ned_encode(
            rng.randrange(2**32), ts, 1, rng.choice([1, 7, 8, 9, rng.randrange(256)]),
            rng.randrange(65536), *[_rf(rng) for _ in range(11)])
    if k == 2:
        # commands that cannot end the flight are also sent to us; the others go elsewhere
        cmd = rng.choice([510, 511, 512, 520, 410, 31000, rng.randrange(65536)])
        if cmd in (20, 21, 22, 176, 185, 192, 400, 511):
            ts = 77
        return mav.command_long_encode(ts, rng.choice([0, 1, 5]), cmd, rng.randrange(256),
                                       *[_rf(rng) for _ in range(7)])
    if k == 3:
        return mav.command_int_encode(77, 1, rng.randrange(256), rng.randrange(65536), 0, 0,
                                      _rf(rng), _rf(rng), _rf(rng), _rf(rng),
                                      rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31), _rf(rng))
    if k == 4:
        name = rng.randbytes(rng.randrange(17))
        return mav.param_set_encode(77, 1, name, _rf(rng), rng.randrange(256))
    if k == 5:
        name = rng.choice([b"COM_OF_LOSS_T", b"ATC_C1_R", rng.randbytes(16)])
        return mav.param_request_read_encode(1, 1, name, rng.randrange(-32768, 32768))
    if k == 6:
        return mav.set_mode_encode(77, rng.randrange(256), rng.randrange(2**32))
    if k == 7:
        return mav.timesync_encode(rng.randrange(-2**63, 2**63), rng.randrange(-2**63, 2**63))
    return mav.heartbeat_encode(rng.randrange(256), rng.randrange(256), rng.randrange(256),
                                rng.randrange(2**32), rng.randrange(256), rng.randrange(256))


def _datagrams(rng, codec, n):
    ok_frames = [codec.encode(_valid_frames(codec, rng)) for _ in range(200)]
    for i in range(n):
        k = rng.randrange(8)
        if k == 0:                                   # random bytes
            d = rng.randbytes(rng.randrange(300))
        elif k == 1:                                 # truncated valid frame
            f = rng.choice(ok_frames)
            d = f[:rng.randrange(len(f))]
        elif k == 2:                                 # bit flips in a valid frame
            b = bytearray(rng.choice(ok_frames))
            for _ in range(rng.randrange(1, 4)):
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            d = bytes(b)
        elif k == 3:                                 # several frames, one cut, junk between
            fs = [rng.choice(ok_frames) for _ in range(rng.randrange(1, 4))]
            fs[rng.randrange(len(fs))] = fs[0][:5]
            d = b"\x00\xfd".join(fs)
        elif k == 4:                                 # a fresh well-formed hostile frame
            d = codec.encode(_valid_frames(codec, rng))
        elif k == 5:                                 # MAVLink 1 magic, lying lengths
            d = bytes([0xFE, rng.randrange(256)]) + rng.randbytes(rng.randrange(40))
        elif k == 6:                                 # unknown message id, valid framing
            b = bytearray(rng.choice(ok_frames))
            b[7:10] = struct.pack("<I", rng.randrange(2**24))[:3]
            d = bytes(b)
        else:                                        # empty / one byte / zeros
            d = rng.choice([b"", b"\xfd", b"\xfe", bytes(rng.randrange(64))])
        yield d


def test_fuzz_100k_datagrams_while_flying():
    rng = random.Random(20260316)
    h = Harness(keep={"COMMAND_ACK", "HEARTBEAT", "PING"})
    h.run(4.5)
    fly = lambda h: h.attitude(h.hover_thrust(2.0))
    h.run(5.0, each=fly)
    h.arm()
    h.set_mode(6, 0, base=129)
    h.run(9.0, each=fly)
    assert h.srv.ap.armed and h.srv.ap.nav_state == (6, 0)
    srv = h.srv
    c = srv.links["offboard"].codec.counters
    before = dict(c.as_dict())
    handled0, ignored0 = srv.counters["handled"], srv.counters["ignored_messages"]
    fuzz = MavCodec(245, 191)
    sent = 0
    sent_bytes = 0
    for i, d in enumerate(_datagrams(rng, fuzz, N)):
        srv.receive("offboard", d)
        sent += 1
        sent_bytes += len(d)
        if i % 50 == 0:                      # keep flying: one valid setpoint, 2 ms of sim
            h.attitude(h.hover_thrust(2.0))
            sent += 1
            srv.run_steps(2)
            h.drain()
    after = c.as_dict()
    d = {k: after[k] - before[k] for k in after}
    # every datagram and byte is accounted for
    assert d["datagrams"] == sent
    assert d["useful"] + d["useless"] == sent
    assert d["bytes"] == d["bytes_ok"] + d["bytes_rejected"] + d["bytes_discarded"]
    assert d["bytes"] >= sent_bytes
    assert d["bad_crc"] > 1000 and d["truncated"] > 1000 and d["unknown_id"] > 1000
    # every accepted frame reached a handler or was counted as ignored
    assert d["frames_ok"] == (srv.counters["handled"] - handled0) + (srv.counters["ignored_messages"] - ignored0)
    assert srv.counters["refused_setpoints"] > 1000
    # it kept flying, in OFFBOARD, and answers
    x = srv.vehicle.x
    assert srv.vehicle.finite() and srv.ap.armed and srv.ap.nav_state == (6, 0)
    assert 1.0 < x[2] < 3.5 and math.cos(x[6]) * math.cos(x[7]) > 0.9
    h.send(h.mav.ping_encode(42, 4242, 0, 0))
    assert any(r.msg.seq == 4242 and r.msg.target_system == 245 for r in h.of("PING"))
    h.run(h.t + 1.1, each=fly)
    assert h.heartbeats()[-1][1:3] == (145, 0x00060000)
