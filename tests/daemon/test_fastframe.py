"""The precompiled framing of the loop's hot path against pymavlink itself: the same frames
(signed and unsigned) out, the same message objects, errors and signing state in."""

from __future__ import annotations

import math
import random
import struct
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from offboard.setpoint import (AttitudeTarget, SetpointError, attitude_target_frame,
                               attitude_target_message)
from offboard.transport.codec import MavCodec, signing_key_from_passphrase
from offboard.transport.fastframe import SKIPPED, UNKNOWN, AttitudeTargetEncoder, FrameDecoder
from offboard.transport.tlog import read_tlog

DATA = Path(__file__).resolve().parents[1] / "data"
TLOGS = sorted(DATA.glob("*.tlog")) + sorted((DATA / "golden").rglob("*.tlog"))
NOW_US = 1_765_000_000_000_000
KEY = signing_key_from_passphrase("correct horse battery staple")


def _setpoints(n, seed=4):
    rnd = random.Random(seed)
    out = [(0, 0, 0, 0, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0),      # all zeros: 1-byte payload
           (0xFFFFFFFF, 255, 255, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 1.0),
           (1234, 1, 1, 3, (-0.0, 1e-45, -1e-40, 0.5), 0.0, 0.0, -6.283, 0.0)]   # -0.0, subnormals
    for _ in range(n):
        q = [rnd.gauss(0, 1) for _ in range(4)]
        s = math.sqrt(sum(c * c for c in q))
        out.append((rnd.randrange(0, 2 ** 32), rnd.randrange(256), rnd.randrange(256), rnd.choice((3, 7)),
                    tuple(c / s for c in q), 0.0, 0.0, rnd.uniform(-6.0, 6.0), rnd.random()))
    return out


def _pair(signed: bool):
    a, b = MavCodec(1, 191), MavCodec(1, 191)
    if signed:
        for c in (a, b):
            c.setup_signing(KEY, now_us=NOW_US, link_id=3)
    return a, b


@pytest.mark.parametrize("signed", [False, True])
def test_attitude_target_encoder_is_byte_identical_to_pymavlink(signed):
    fast, ref = _pair(signed)
    enc = AttitudeTargetEncoder(fast)
    for sp in _setpoints(600):                  # > 256 frames: the sequence number wraps
        tb, ts, tc, mask, q, rr, pr, yr, thrust = sp
        want = ref.encode(ref.mav.set_attitude_target_encode(tb, ts, tc, mask, list(q), rr, pr, yr, thrust))
        got = enc.encode(tb, ts, tc, mask, q, rr, pr, yr, thrust)
        assert type(got) is bytes
        assert got == want, sp
    assert fast.mav.seq == ref.mav.seq
    assert fast.counters.as_dict() == ref.counters.as_dict()
    assert fast.mav.signing.timestamp == ref.mav.signing.timestamp


@pytest.mark.parametrize("signed", [False, True])
def test_attitude_target_frames_are_read_back_by_a_pymavlink_receiver(signed):
    tx, _ = _pair(signed)
    rx = MavCodec(1, 1)
    if signed:
        rx.setup_signing(KEY, now_us=NOW_US, require_signing=True)
    enc = AttitudeTargetEncoder(tx)
    sps = _setpoints(50)
    for tb, ts, tc, mask, q, rr, pr, yr, thrust in sps:
        (m,) = rx.decode(enc.encode(tb, ts, tc, mask, q, rr, pr, yr, thrust))
        assert m.get_type() == "SET_ATTITUDE_TARGET" and m._signed is signed
        assert (m.time_boot_ms, m.target_system, m.target_component, m.type_mask) == (tb, ts, tc, mask)
        assert m.q == [struct.unpack("<f", struct.pack("<f", c))[0] for c in q]
    assert rx.counters.frames_ok == len(sps) and rx.counters.bad_signature == 0


def test_attitude_target_frame_is_the_message_path_and_refuses_what_it_refuses():
    fast, ref = _pair(False)
    enc = AttitudeTargetEncoder(fast)
    sp = AttitudeTarget((0.9238795325112867, 0.0, 0.0, 0.3826834323650898), 0.55, 0.25, 3)
    assert attitude_target_frame(enc, sp, 4321, 1, 1) == ref.encode(attitude_target_message(ref.mav, sp, 4321, 1, 1))
    bad = [AttitudeTarget((1.0, 0.0, 0.0, 0.1), 0.5, 0.0, 7),
           AttitudeTarget((math.nan, 0.0, 0.0, 0.0), 0.5, 0.0, 7),
           AttitudeTarget((1.0, 0.0, 0.0, 0.0), 1.0001, 0.0, 7),
           AttitudeTarget((1.0, 0.0, 0.0, 0.0), math.inf, 0.0, 7),
           AttitudeTarget((1.0, 0.0, 0.0, 0.0), 0.5, math.nan, 3),
           AttitudeTarget((1.0, 0.0, 0.0, 0.0), 0.5, 0.0, 0x80)]
    seq = fast.mav.seq
    for b in bad:
        with pytest.raises(SetpointError):
            attitude_target_frame(enc, b, 0, 1, 1)
    for tb in (-1, 2 ** 32, 1.5):
        with pytest.raises(SetpointError, match="time_boot_ms"):
            attitude_target_frame(enc, sp, tb, 1, 1)
    assert fast.mav.seq == seq and fast.counters.sent_frames == 1     # nothing refused was framed


# ---------------------------------------------------------------------------- decoding
def _frames():
    out = []
    for path in TLOGS:
        out += [p for _, p in read_tlog(path)]
    return out


def _same(m_fast, m_ref):
    assert type(m_fast) is type(m_ref)
    assert m_fast.get_type() == m_ref.get_type()
    for k in m_ref.get_fieldnames():
        assert repr(getattr(m_fast, k)) == repr(getattr(m_ref, k)), k     # (NaN, -0.0, lists, bytes)
    hf, hr = m_fast.get_header(), m_ref.get_header()
    assert vars(hf) == vars(hr)
    assert (m_fast._signed, m_fast._link_id, m_fast._crc) == (m_ref._signed, m_ref._link_id, m_ref._crc)
    assert m_fast._msgbuf == m_ref._msgbuf and type(m_fast._msgbuf) is type(m_ref._msgbuf)
    assert m_fast._payload == m_ref._payload
    assert m_fast.to_dict().keys() == m_ref.to_dict().keys()


def _outcome(fn):
    try:
        return fn(), None
    except mavlink2.MAVError as exc:
        return None, str(exc)


def _check(dec, mav_ref, frame):
    got, err_got = _outcome(lambda: dec.decode(bytes(frame), 0, len(frame)))
    want, err_want = _outcome(lambda: mav_ref.decode(bytearray(frame)))
    assert err_got == err_want
    if want is None:
        return None
    if want.get_type().startswith("UNKNOWN_"):
        assert got is UNKNOWN
        return None
    if got is SKIPPED:
        return want
    _same(got, want)
    return want


def test_decoder_gives_pymavlink_objects_for_every_frame_of_the_recorded_logs():
    frames = [f for f in _frames() if f[0] == 0xFD]
    assert len(frames) > 1000
    dec = FrameDecoder(mavlink2.MAVLink(None))
    ref = mavlink2.MAVLink(None)
    types = set()
    for f in frames:
        m = _check(dec, ref, f)
        if m is not None:
            types.add(m.get_type())
    # arrays, strings, extensions and plain messages all went through
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "STATUSTEXT", "COMMAND_ACK",
            "SET_ATTITUDE_TARGET"} <= types, types


def test_decoder_errors_are_pymavlink_errors_on_corrupted_and_cut_frames():
    rnd = random.Random(7)
    frames = [f for f in _frames() if f[0] == 0xFD]
    dec = FrameDecoder(mavlink2.MAVLink(None))
    ref = mavlink2.MAVLink(None)
    errors = 0
    for f in rnd.sample(frames, 300):
        g = bytearray(f)
        k = rnd.randrange(3, len(g))           # keep the magic, the length and the flags
        g[k] ^= 1 << rnd.randrange(8)
        got, err_got = _outcome(lambda: dec.decode(bytes(g), 0, len(g)))
        want, err_want = _outcome(lambda: ref.decode(bytearray(g)))
        assert err_got == err_want
        errors += err_want is not None
    assert errors > 250                         # most flips break the CRC; both say so alike


def _signed_traffic():
    good = MavCodec(1, 1)
    good.setup_signing(KEY, now_us=NOW_US, link_id=1)
    wrong = MavCodec(1, 1)
    wrong.setup_signing(signing_key_from_passphrase("nope"), now_us=NOW_US, link_id=1)
    stale = MavCodec(1, 1)
    stale.setup_signing(KEY, now_us=NOW_US - 3_600_000_000, link_id=2)   # an hour old
    plain = MavCodec(1, 1)
    out = []
    for k in range(40):
        for c in (good, wrong, stale, plain):
            out.append(c.encode(c.mav.local_position_ned_encode(k, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)))
            out.append(c.encode(c.mav.heartbeat_encode(2, 12, 0x81, 0x60000, 4)))
    replay = out[:8]                             # the same signed frames again: old timestamps
    radio = plain.encode(plain.mav.radio_status_encode(200, 180, 90, 10, 10, 0, 0))
    return out + replay + [radio]


@pytest.mark.parametrize("require", [True, False])
def test_decoder_signing_outcomes_and_state_are_pymavlink_s(require):
    a, b = MavCodec(1, 191), MavCodec(1, 191)
    for c in (a, b):
        c.setup_signing(KEY, now_us=NOW_US, require_signing=require)
    dec = FrameDecoder(a.mav)
    outcomes = set()
    for f in _signed_traffic():
        got, err_got = _outcome(lambda: dec.decode(bytes(f), 0, len(f)))
        want, err_want = _outcome(lambda: b.mav.decode(bytearray(f)))
        assert err_got == err_want
        if want is not None:
            _same(got, want)
            outcomes.add(("signed" if want._signed else "unsigned"))
        else:
            outcomes.add(err_want)
        sa, sb = a.mav.signing, b.mav.signing
        assert sa.stream_timestamps == sb.stream_timestamps and sa.timestamp == sb.timestamp
        assert ((sa.sig_count, sa.goodsig_count, sa.badsig_count, sa.unsigned_count, sa.reject_count)
                == (sb.sig_count, sb.goodsig_count, sb.badsig_count, sb.unsigned_count, sb.reject_count))
    assert "signed" in outcomes and ("Invalid signature" in outcomes) == require


def test_codec_decode_ids_builds_only_those_and_counts_all_alike():
    """A codec that builds only some message ids counts every byte, frame and id as one that
    builds them all (signed and unsigned traffic, junk and cut frames)."""
    stream = [p for path in TLOGS for _, p in read_tlog(path)]
    stream += [b"\x00junk", stream[5][:7], stream[6] + stream[7][:9]] + _signed_traffic()
    for signed in (False, True):
        full, some = MavCodec(1, 191), MavCodec(1, 191)
        if signed:
            for c in (full, some):
                c.setup_signing(KEY, now_us=NOW_US, require_signing=True)
        ids = {0, 31, 32, 77, 253, 245}
        some.decode_ids = ids
        assert some.decode_ids == frozenset(ids)
        for d in stream:
            got = some.decode(d)
            want = [m for m in full.decode(d) if m.get_msgId() in ids]
            assert [m._msgbuf for m in got] == [m._msgbuf for m in want]
        assert some.counters.as_dict() == full.counters.as_dict()
        assert some.counters.by_id == full.counters.by_id
        assert some.counters.frames_ok > (80 if signed else 1000)
        assert set(some.counters.by_id) - ids                 # others were seen and counted
        if signed:                                            # the unsigned log was refused
            assert some.counters.unsigned_rejected > 1000


@pytest.mark.parametrize("name", ["hover", "step"])
def test_daemon_reads_every_message_it_uses_when_it_builds_only_its_ids(name, monkeypatch):
    """A recorded flight through a core that builds every message and through one that builds
    only DAEMON_MESSAGE_IDS: the same datagrams out, at the same times (a message the daemon
    reads but did not list would change them)."""
    import offboard.daemon as daemon_mod
    from offboard.config import load_config
    from offboard.replay import read_time_base, replay_daemon_flight
    d = DATA / "golden" / name
    cfg = load_config(str(d / "config.yaml"), [])

    def sent():
        r = replay_daemon_flight(cfg, (d / "flight.tlog").read_bytes(),
                                 time_base_us=read_time_base(d / "flight.tlog"))
        return r.sent, r.core.codec.counters.as_dict()

    some, c_some = sent()
    monkeypatch.setattr(daemon_mod, "DAEMON_MESSAGE_IDS", None)
    every, c_every = sent()
    assert len(some) > 300 and some == every and c_some == c_every
