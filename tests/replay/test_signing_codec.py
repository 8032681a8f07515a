"""MAVLink 2 signing at the codec: what a receiver that requires signing drops, counts and
lets through (the end-to-end flights are in test_signing_e2e.py)."""

from __future__ import annotations


import pytest

from offboard.transport.codec import (MavCodec, read_signing_key_file,
                                      signing_key_from_passphrase)

NOW_US = 1_765_000_000_000_000
KEY = signing_key_from_passphrase("correct horse battery staple")
WRONG = signing_key_from_passphrase("not the key")


def vehicle(require=True):
    c = MavCodec(1, 1)
    c.setup_signing(KEY, now_us=NOW_US, require_signing=require)
    return c


def peer(key=None, now_us=NOW_US, sysid=1, compid=191):
    c = MavCodec(sysid, compid)
    if key is not None:
        c.setup_signing(key, now_us=now_us)
    return c


def attack_frames(c: MavCodec) -> dict[str, bytes]:
    m = c.mav
    return {
        "HEARTBEAT": c.encode(m.heartbeat_encode(18, 8, 0, 0, 4)),
        "ARM": c.encode(m.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
        "DO_SET_MODE": c.encode(m.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)),
        "SET_MODE": c.encode(m.set_mode_encode(1, 1, 0x00060000)),
        "SET_ATTITUDE_TARGET": c.encode(m.set_attitude_target_encode(
            0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.9)),
        "PARAM_SET": c.encode(m.param_set_encode(1, 1, b"COM_OF_LOSS_T", 60.0, 9)),
        "SETUP_SIGNING": c.encode(m.setup_signing_encode(1, 1, bytes(32), 0)),
    }


def exempt_frames(c: MavCodec) -> dict[str, bytes]:
    m = c.mav
    return {
        "RADIO_STATUS": c.encode(m.radio_status_encode(200, 180, 90, 10, 10, 0, 0)),
        "ADSB_VEHICLE": c.encode(m.adsb_vehicle_encode(
            0xABCDEF, 473977420, 85455940, 0, 500000, 0, 0, 0, b"INTRUDER", 0, 1, 0, 0)),
        "COLLISION": c.encode(m.collision_encode(0, 0xABCDEF, 1, 1, 10.0, 20.0, 5.0)),
    }


def test_unsigned_frames_dropped_and_counted_exempt_ones_pass():
    rx = vehicle()
    att = peer(None)
    for name, frame in attack_frames(att).items():
        assert rx.decode(frame) == [], name
    assert rx.counters.unsigned_rejected == 7
    assert rx.counters.frames_ok == 0
    got = [rx.decode(f) for f in exempt_frames(att).values()]
    assert [g[0].get_type() for g in got] == ["RADIO_STATUS", "ADSB_VEHICLE", "COLLISION"]
    assert rx.counters.frames_ok == 3 and rx.counters.unsigned_rejected == 7
    c = rx.counters
    assert c.bytes == c.bytes_ok + c.bytes_rejected + c.bytes_discarded


def test_wrong_key_rejected_as_bad_signature():
    rx = vehicle()
    for name, frame in attack_frames(peer(WRONG)).items():
        assert rx.decode(frame) == [], name
    assert rx.counters.bad_signature == 7 and rx.counters.unsigned_rejected == 0


def test_right_key_accepted_and_optional_signing_accepts_unsigned():
    rx = vehicle()
    frames = attack_frames(peer(KEY))
    assert [rx.decode(f)[0].get_type() for f in frames.values()] == [
        "HEARTBEAT", "COMMAND_LONG", "COMMAND_LONG", "SET_MODE", "SET_ATTITUDE_TARGET",
        "PARAM_SET", "SETUP_SIGNING"]
    lax = vehicle(require=False)
    assert len(lax.decode(attack_frames(peer(None))["ARM"])) == 1


def test_captured_frame_replayed_is_rejected():
    rx = vehicle()
    g = peer(KEY)
    arm = g.encode(g.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    later = g.encode(g.mav.heartbeat_encode(18, 8, 0, 0, 4))
    assert len(rx.decode(arm)) == 1 and len(rx.decode(later)) == 1
    assert rx.decode(arm) == []                               # same timestamp again: old
    assert rx.counters.bad_signature == 1


def test_a_forged_future_frame_does_not_lock_out_the_genuine_stream():
    """pymavlink records the stream timestamp before checking the signature; the codec
    undoes that for a rejected frame, so a forger cannot make genuine frames look old."""
    rx = vehicle()
    genuine = peer(KEY)
    forger = peer(WRONG, now_us=NOW_US + 3600 * 10**6)      # same ids and link, an hour ahead
    hb = lambda c: c.encode(c.mav.heartbeat_encode(18, 8, 0, 0, 4))
    assert len(rx.decode(hb(genuine))) == 1
    assert rx.decode(hb(forger)) == []
    assert len(rx.decode(hb(genuine))) == 1
    assert rx.counters.bad_signature == 1


def test_key_file_is_sha256_of_passphrase(tmp_path):
    f = tmp_path / "key"
    f.write_text("correct horse battery staple\n")
    assert read_signing_key_file(f) == KEY
    import hashlib
    assert KEY == hashlib.sha256(b"correct horse battery staple").digest()
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ValueError, match="empty"):
        read_signing_key_file(tmp_path / "empty")
    assert len(KEY) == 32


def test_mavlink1_frames_cannot_be_signed_and_are_dropped():
    from pymavlink.dialects.v10 import common as mavlink1
    mav = mavlink1.MAVLink(None, srcSystem=9, srcComponent=1)
    frame = bytes(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav))
    assert frame[0] == 0xFE
    rx = vehicle()
    assert rx.decode(frame) == [] and rx.counters.unsigned_rejected == 1


def test_unsigned_heartbeats_dropped_are_counted_per_system():
    """What the daemon names when it hears no autopilot: whose unsigned heartbeats (MAVLink 2
    and 1) were dropped because signing is required; other unsigned frames only in the total."""
    from pymavlink.dialects.v10 import common as mavlink1
    rx = vehicle()
    hb = lambda c: c.encode(c.mav.heartbeat_encode(2, 12, 0, 0, 3))       # noqa: E731
    a, b = peer(sysid=1, compid=1), peer(sysid=7, compid=1)
    for _ in range(3):
        assert rx.decode(hb(a)) == []
    assert rx.decode(hb(b)) == []
    assert rx.decode(a.encode(a.mav.ping_encode(1, 2, 0, 0))) == []        # not a heartbeat
    v1 = mavlink1.MAVLink(None, srcSystem=9, srcComponent=1)
    assert rx.decode(bytes(v1.heartbeat_encode(2, 12, 0, 0, 3).pack(v1))) == []
    signed = peer(KEY, sysid=4, compid=1)
    assert [m.get_type() for m in rx.decode(hb(signed))] == ["HEARTBEAT"]  # accepted, not counted
    c = rx.counters
    assert c.unsigned_heartbeats == {1: 3, 7: 1, 9: 1}
    assert c.unsigned_rejected == 6
    assert "unsigned_heartbeats" not in c.as_dict() and "unsigned_rejected=6" in c.summary()
