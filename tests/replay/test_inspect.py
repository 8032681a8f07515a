"""offboard inspect on the real PX4 logs of tests/data, and on a synthetic damaged log.

Message counts are checked against pymavlink's own reading of the same file (the ``oracle``
fixture: ``mavutil.mavlink_connection`` + ``recv_match``), not against figures read off this
project's decoder. The flight facts (times, modes, ACKs) agree with tests/data/SOURCES.md."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from offboard import cli
from offboard.logtools import armed_spells, inspect_tlog, setpoint_problems
from offboard.transport.codec import MavCodec
from offboard.transport.tlog import TlogWriter
from tests.pymavlink_oracle import pymavlink_reading

DATA = Path(__file__).resolve().parents[1] / "data"
REAL = DATA / "px4_quad_real_manual_offboard-rejected_2020-06-12.tlog"
SITL = DATA / "px4_sih_sitl_offboard_attitude.tlog"
MAV1 = DATA / "px4_quad_bench_mavlink1_2014-11-18.tlog"


@pytest.fixture(scope="module")
def oracle():
    return {p: pymavlink_reading(p) for p in (REAL, SITL, MAV1)}


@pytest.fixture(scope="module")
def real():
    return inspect_tlog(REAL)


@pytest.fixture(scope="module")
def sitl():
    return inspect_tlog(SITL)


def kinds(summary, kind, sysid=None):
    return [e for e in summary["timeline"] if e["kind"] == kind
            and (sysid is None or e["sysid"] == sysid)]


def first(summary, pred, after=0.0):
    for e in summary["timeline"]:
        if e["t_s"] >= after and pred(e):
            return e
    raise AssertionError("no such timeline entry")


# --------------------------------------------------------------- against pymavlink
@pytest.mark.parametrize("path", [REAL, SITL, MAV1], ids=lambda p: p.name[:20])
def test_counts_agree_with_pymavlink(oracle, path):
    ours = inspect_tlog(path)
    theirs = oracle[path]
    assert sum(theirs["by_type"].values()) > 100
    # every message type, unknown ids included, the same number of times
    assert {k: v["count"] for k, v in ours["messages"].items()} == dict(theirs["by_type"])
    assert ours["records"] == sum(theirs["by_type"].values())
    for name, m in ours["messages"].items():
        if name.startswith("UNKNOWN_"):
            # pymavlink's MAVLink_unknown carries no header: it reports source 0/0, where we read
            # the source from the frame header. Same total, so only the attribution differs.
            assert dict(theirs["by_source"]).get((name, "0/0")) == m["count"]
            assert "0/0" not in m["by_source"]
        else:
            assert m["by_source"] == {src: n for (t, src), n in theirs["by_source"].items()
                                      if t == name}
    # unknown_frames counts the UNKNOWN_<id> frames pymavlink also reports as unknown
    assert ours["unknown_frames"] == sum(n for k, n in theirs["by_type"].items()
                                         if k.startswith("UNKNOWN_"))
    # pymavlink reports bytes outside any frame as BAD_DATA (one per run of them, its own
    # granularity); we count the bytes: there are some exactly when it reports some
    assert (ours["noise_bytes"] > 0) == (theirs["bad_data"] > 0)
    assert ours["corrupt_frames"] == 0 and ours["noise_frames"] == 0


@pytest.mark.parametrize("path", [REAL, SITL, MAV1], ids=lambda p: p.name[:20])
def test_link_gaps_and_odometry_resets_agree_with_pymavlink(oracle, path):
    """The gaps between autopilot heartbeats (more than 3 s, or from the last one to the end of
    the log) and the ODOMETRY.reset_counter steps, as pymavlink's reading gives them."""
    ours = inspect_tlog(path)
    theirs = oracle[path]
    t0, end_s = theirs["first_us"], (theirs["last_us"] - theirs["first_us"]) / 1e6
    want = []
    for src, beats in sorted(theirs["autopilot_heartbeats"].items()):
        ts = [(t - t0) / 1e6 for t in beats]
        for a, b in zip(ts, ts[1:] + [None]):
            if (end_s if b is None else b) - a > 3.0:
                want.append((src, a, (end_s if b is None else b) - a, b is None))
    got = [((g["sysid"], g["compid"]), g["t_s"], g["length_s"], g["to_end_of_log"])
           for g in ours["link_gaps"]]
    assert [(w[0], w[3]) for w in want] == [(g[0], g[3]) for g in got]
    assert [w[1:3] for w in want] == [pytest.approx(g[1:3], abs=1e-5) for g in got]
    steps = [(src, (t - t0) / 1e6, a, b) for src, rows in sorted(theirs["odometry_reset_counter"].items())
             for (_, a), (t, b) in zip(rows, rows[1:]) if a != b]
    odo = [e for e in ours["estimator_resets"] if e["message"] == "ODOMETRY"]
    assert [((e["sysid"], e["compid"]), e["reset_counter_before"], e["reset_counter_after"])
            for e in odo] == [(s, a, b) for s, _, a, b in steps]
    assert [e["t_s"] for e in odo] == pytest.approx([t for _, t, _, _ in steps], abs=1e-5)
    assert len(want) == {REAL: 3, SITL: 0, MAV1: 1}[path]
    assert len(steps) == {REAL: 0, SITL: 4, MAV1: 0}[path]      # PX4's resets while booting


# --------------------------------------------------------------- the real vehicle (2020)
def test_real_log_systems_and_counts(real, oracle):
    assert real["records"] == sum(oracle[REAL]["by_type"].values())
    assert real["corrupt_frames"] == 0
    assert real["unknown_frames"] == 0
    assert oracle[REAL]["bad_data"] == 1
    assert real["noise_bytes"] == 85          # the file ends in 85 zero bytes of padding
    assert real["noise_segments"] == [{"offset": 692139, "length": 85}]
    ids = {(s["sysid"], s["compid"]): s for s in real["systems"]}
    assert set(ids) == {(1, 1), (255, 0)}
    assert (ids[(1, 1)]["type"], ids[(1, 1)]["autopilot"]) == ("QUADROTOR", "PX4")
    assert ids[(255, 0)]["type"] == "GCS"
    assert real["messages"]["ATTITUDE"]["count"] == oracle[REAL]["by_type"]["ATTITUDE"]
    assert real["messages"]["ATTITUDE"]["rate_hz"] == pytest.approx(7.0, abs=0.1)
    assert real["messages"]["RC_CHANNELS"]["rate_hz"] == pytest.approx(1.75, abs=0.05)
    assert real["duration_s"] == pytest.approx(597.6, abs=0.1)


def test_real_log_three_armed_spells(real):
    spells = armed_spells(real, 1, 1)
    assert len(spells) == 3
    starts = [a for a, _ in spells]
    durations = [b - a for a, b in spells]
    assert starts == pytest.approx([137.79, 288.78, 311.79], abs=0.05)
    assert durations == pytest.approx([14.0, 10.0, 8.0], abs=0.1)
    assert sum(durations) == pytest.approx(32.0, abs=0.2)


def test_real_log_manual_throughout(real):
    modes = kinds(real, "mode", sysid=1)
    assert [m["mode"] for m in modes] == ["MANUAL"]
    assert (modes[0]["main_mode"], modes[0]["sub_mode"]) == (1, 0)
    # the GCS heartbeat (autopilot INVALID) carries no vehicle mode
    assert not kinds(real, "mode", sysid=255)


def test_real_log_offboard_rejections_and_battery(real):
    texts = [(e["t_s"], e["text"], e["severity"]) for e in kinds(real, "statustext")]
    rejects = [t for t, text, _ in texts if text == "REJECT OFFBOARD"]
    assert len(rejects) == 2
    assert rejects[0] < 1.0 and rejects[1] > 580.0
    battery = [(t, sev) for t, text, sev in texts if "low battery" in text]
    assert battery == [(pytest.approx(543.69, abs=0.01), "CRITICAL")]
    assert any(text == "Takeoff detected" for _, text, _ in texts)


# --------------------------------------------------------------- the genuine PX4 SITL session
def test_sitl_log_both_directions(sitl, oracle):
    theirs = oracle[SITL]
    assert sitl["records"] == sum(theirs["by_type"].values())
    assert sitl["corrupt_frames"] == 0 and sitl["noise_bytes"] == 0 and theirs["bad_data"] == 0
    # ids 8, 380, 410, 411, 436: not in pymavlink's common, all from the vehicle
    unknown = {k: n for k, n in theirs["by_type"].items() if k.startswith("UNKNOWN_")}
    assert set(unknown) == {"UNKNOWN_8", "UNKNOWN_380", "UNKNOWN_410", "UNKNOWN_411",
                            "UNKNOWN_436"}
    assert sitl["unknown_frames"] == sum(unknown.values())
    ids = {(s["sysid"], s["compid"]): s for s in sitl["systems"]}
    assert set(ids) == {(4, 1), (245, 191)}
    # pymavlink gives unknown-id frames no source (0/0): they are the vehicle's (4/1)
    assert ids[(4, 1)]["frames"] == sum(n for (_, src), n in theirs["by_source"].items()
                                        if src in ("4/1", "0/0"))
    assert ids[(245, 191)]["frames"] == sum(n for (_, src), n in theirs["by_source"].items()
                                            if src == "245/191")
    # one link in both directions: no frame missing from either sequence (pymavlink's mavloss
    # says 0.8 %: it cannot decode the 114 frames of ids its dialect lacks)
    assert ids[(4, 1)]["seq_lost"] == 0 and ids[(245, 191)]["seq_lost"] == 0
    assert ids[(245, 191)]["type"] == "ONBOARD_CONTROLLER"
    msgs = sitl["messages"]
    assert msgs["SET_ATTITUDE_TARGET"]["by_source"] == {
        "245/191": theirs["by_source"][("SET_ATTITUDE_TARGET", "245/191")]}
    assert msgs["LOCAL_POSITION_NED"]["count"] == theirs["by_type"]["LOCAL_POSITION_NED"]
    assert len(kinds(sitl, "event")) == msgs["UNKNOWN_410"]["count"] == unknown["UNKNOWN_410"]


def test_sitl_log_offboard_accepted_while_disarmed(sitl):
    req = first(sitl, lambda e: e["kind"] == "command" and e["command"] == 176)
    assert req["params"][:3] == [1.0, 6.0, 0.0] and req["t_s"] == pytest.approx(8.96, abs=0.01)
    acks = [e for e in kinds(sitl, "ack") if e["command"] == 176 and abs(e["t_s"] - req["t_s"]) < 0.1]
    assert [a["result_name"] for a in acks] == ["ACCEPTED", "ACCEPTED"]      # PX4 ACKs twice
    mode = first(sitl, lambda e: e["kind"] == "mode" and e["mode"] == "OFFBOARD")
    assert mode["t_s"] == pytest.approx(9.19, abs=0.01)
    assert not mode["base_mode"] & 128                                     # disarmed
    assert not kinds(sitl, "arm") or kinds(sitl, "arm")[0]["t_s"] > mode["t_s"]


def test_sitl_log_arming_refused_then_accepted(sitl):
    arm_acks = [e for e in kinds(sitl, "ack") if e["command"] == 400]
    assert [a["result_name"] for a in arm_acks] == ["TEMPORARILY_REJECTED", "ACCEPTED"]
    assert arm_acks[0]["t_s"] == pytest.approx(10.57, abs=0.01)
    assert arm_acks[1]["t_s"] == pytest.approx(10.69, abs=0.01)
    # PX4 main says why in an EVENT (not a STATUSTEXT) right after the refusal
    ev = first(sitl, lambda e: e["kind"] == "event", after=arm_acks[0]["t_s"])
    assert ev["t_s"] - arm_acks[0]["t_s"] < 0.01 and ev["log_level"] == "CRITICAL"
    arms = kinds(sitl, "arm", sysid=4)
    assert len(arms) == 1 and arms[0]["t_s"] == pytest.approx(11.23, abs=0.01)


def test_sitl_log_climb_in_offboard(sitl):
    offb_armed = first(sitl, lambda e: e["kind"] == "mode" and e["mode"] == "OFFBOARD"
                       and e["base_mode"] & 128)
    assert offb_armed["t_s"] == pytest.approx(12.25, abs=0.01)
    (alt,) = sitl["altitude"]
    assert (alt["sysid"], alt["compid"]) == (4, 1)
    assert alt["climb_after_arm_m"] == pytest.approx(2.0, abs=0.1)
    assert alt["t_climb_max_s"] == pytest.approx(13.8, abs=0.05)
    in_air = first(sitl, lambda e: e["kind"] == "landed_state" and e["landed_state"] == "IN_AIR",
                   after=offb_armed["t_s"] - 0.01)
    assert in_air["t_s"] < 12.3


def test_sitl_log_failsafe_rtl_land_and_disarm(sitl):
    modes = [(e["t_s"], e["mode"]) for e in kinds(sitl, "mode", sysid=4)]
    names = [m for _, m in modes]
    assert names == ["AUTO.LOITER", "OFFBOARD", "AUTO.LOITER", "OFFBOARD", "AUTO.RTL",
                     "AUTO.LAND", "OFFBOARD"]
    t_rtl = dict((m, t) for t, m in modes)["AUTO.RTL"]
    assert t_rtl == pytest.approx(23.43, abs=0.01)
    rtl = first(sitl, lambda e: e["kind"] == "mode" and e["mode"] == "AUTO.RTL")
    assert (rtl["main_mode"], rtl["sub_mode"], rtl["custom_mode"]) == (4, 5, 0x05040000)
    crit = first(sitl, lambda e: e["kind"] == "system_status" and e["sysid"] == 4, after=t_rtl)
    assert crit["name"] == "CRITICAL" and crit["t_s"] == t_rtl
    # the re-request is refused by commander after the receiver's ACCEPTED; NAV_LAND accepted
    acks = [(e["name"], e["result_name"]) for e in kinds(sitl, "ack") if e["t_s"] > t_rtl]
    assert acks == [("DO_SET_MODE", "ACCEPTED"), ("DO_SET_MODE", "TEMPORARILY_REJECTED"),
                    ("NAV_LAND", "ACCEPTED")]
    land = first(sitl, lambda e: e["kind"] == "mode" and e["mode"] == "AUTO.LAND")
    assert land["t_s"] == pytest.approx(24.45, abs=0.01)
    landed = [e for e in kinds(sitl, "landed_state") if e["t_s"] > t_rtl]
    assert [e["landed_state"] for e in landed] == ["LANDING", "ON_GROUND"]
    assert landed[1]["t_s"] == pytest.approx(30.14, abs=0.01)
    (disarm,) = kinds(sitl, "disarm", sysid=4)
    assert disarm["t_s"] == pytest.approx(32.58, abs=0.01)
    assert 2.0 <= disarm["t_s"] - landed[1]["t_s"] <= 3.0          # COM_DISARM_LAND 2 s
    assert armed_spells(sitl, 4) == [(pytest.approx(11.23, abs=0.01), disarm["t_s"])]


def test_sitl_log_invalid_setpoints_flagged(sitl):
    bad = kinds(sitl, "invalid_setpoint")
    assert all(e["sysid"] == 245 and e["message"] == "SET_ATTITUDE_TARGET" for e in bad)
    assert [e["t_s"] for e in bad] == pytest.approx([19.256, 19.276, 19.296, 20.556, 20.576, 20.596],
                                                    abs=0.002)
    assert [e["problems"] for e in bad[:3]] == [["thrust not finite"]] * 3
    assert all("zero quaternion" in e["problems"][0] for e in bad[3:])


def test_sitl_log_offboard_loss_timing(sitl):
    """The last setpoint is at 21.9 s; PX4 reports AUTO.RTL 1.5 s later (its 1 Hz heartbeat)."""
    from offboard.logtools import scan_tlog, Record
    codec = MavCodec(255, 190)
    t0 = None
    last = None
    for item in scan_tlog(SITL.read_bytes()):
        if not isinstance(item, Record):
            continue
        t0 = item.t_us if t0 is None else t0
        for m in codec.decode(item.packet):
            if m.get_type() == "SET_ATTITUDE_TARGET":
                last = (item.t_us - t0) / 1e6
    rtl = first(sitl, lambda e: e["kind"] == "mode" and e["mode"] == "AUTO.RTL")
    assert last == pytest.approx(21.9, abs=0.05)
    assert rtl["t_s"] - last == pytest.approx(1.5, abs=0.1)


# --------------------------------------------------------------- damaged logs and the CLI
def _att(codec, q, thrust, type_mask=7):
    return codec.mav.set_attitude_target_encode(1000, 1, 1, type_mask, q, 0.0, 0.0, 0.0, thrust)


def test_damaged_log_counts_not_fatal(tmp_path):
    gcs = MavCodec(245, 191)
    veh = MavCodec(1, 1)
    path = tmp_path / "damaged.tlog"
    with TlogWriter(path) as w:
        t = 1_700_000_000_000_000
        w.write(t, veh.encode(veh.mav.heartbeat_encode(2, 12, 1 | 128, 0x00060000, 4, 3)))
        good = bytearray(gcs.encode(_att(gcs, [1, 0, 0, 0], 0.5)))
        bad = bytearray(good)
        bad[12] ^= 0xFF                                   # payload byte flipped: CRC fails
        w.write(t + 10_000, bytes(bad))
        w.write(t + 20_000, bytes(good))
        w._f.write(b"\x00garbage\xff" * 3)                # noise between records
        unknown = bytearray(b"\xfd\x02\x00\x00\x07\x01\x01\x39\x30\x00\xaa\xbb\x00\x00")
        w.write(t + 30_000, bytes(unknown))               # msg id 12345: unknown
        w.write(t + 40_000, gcs.encode(_att(gcs, [0.9, 0, 0, 0], 0.5)))
        w.write(t + 50_000, gcs.encode(_att(gcs, [1, 0, 0, 0], 1.2)))
        w.write(t + 60_000, gcs.encode(_att(gcs, [math.nan, 0, 0, 0], 0.0, type_mask=7 | 128)))
        pos = gcs.mav.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0x09F8, 0.0, math.inf, -2.0, 0, 0, 0, 0, 0, 0, 0.0, 0)
        w.write(t + 70_000, gcs.encode(pos))
        pos_ok = gcs.mav.set_position_target_local_ned_encode(   # NaN only in ignored fields
            0, 1, 1, 1, 0x09F8, 1.0, 2.0, -2.0, math.nan, math.nan, math.nan, math.nan,
            math.nan, math.nan, 0.0, math.nan)
        w.write(t + 80_000, gcs.encode(pos_ok))
    s = inspect_tlog(path)
    assert s["corrupt_frames"] == 1
    assert s["unknown_frames"] == 1 and s["messages"]["UNKNOWN_12345"]["count"] == 1
    assert s["noise_bytes"] == 27
    bad_sp = kinds(s, "invalid_setpoint")
    assert [e["problems"] for e in bad_sp] == [["|q| = 0.9"], ["thrust 1.2 outside 0..1"],
                                               ["y not finite"]]
    assert [e["t_s"] for e in bad_sp] == pytest.approx([0.04, 0.05, 0.07])
    (mode,) = kinds(s, "mode")
    assert (mode["mode"], mode["main_mode"], mode["sub_mode"]) == ("OFFBOARD", 6, 0)
    assert [e["kind"] for e in s["timeline"][:3]] == ["arm", "mode", "system_status"]


def test_setpoint_problems_quaternion_tolerance():
    c = MavCodec(245, 191)
    ok = _att(c, [1.0 + 0.9e-3, 0, 0, 0], 0.0)
    off = _att(c, [1.0 + 1.1e-3, 0, 0, 0], 1.0)
    assert setpoint_problems(ok) == []
    assert len(setpoint_problems(off)) == 1
    assert setpoint_problems(_att(c, [1, 0, 0, 0], 0.5, type_mask=3)) == []       # yaw rate 0 used
    assert setpoint_problems(_att(c, [1, 0, 0, 0], math.inf, type_mask=7 | 64)) == []  # thrust ignored


def test_cli_json_and_text(capsys):
    assert cli.main(["inspect", str(SITL), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("systems", "messages", "corrupt_frames", "timeline"):
        assert key in out
    modes = [e for e in out["timeline"] if e["kind"] == "mode"]
    assert {"main_mode", "sub_mode", "mode"} <= set(modes[0])
    assert cli.main(["inspect", str(REAL)]) == 0
    text = capsys.readouterr().out
    assert "REJECT OFFBOARD" in text and "MANUAL" in text and "QUADROTOR / PX4" in text


def test_cli_missing_file(tmp_path, capsys):
    assert cli.main(["inspect", str(tmp_path / "nope.tlog")]) == 2
    assert "cannot read" in capsys.readouterr().err
