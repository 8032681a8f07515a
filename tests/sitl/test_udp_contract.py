"""The contract, message by message, against a running ``plant-sitl`` over loopback UDP with
pymavlink, in lockstep (free phases at --speed 4): everything is judged in simulation time."""
from __future__ import annotations

import json
import random
import re
import signal

import numpy as np
import pytest

from offboard.transport.tlog import read_tlog

from .udp_client import NAN, Client, SitlProcess, hover

OFFBOARD, HOLD, RTL, LAND = 0x00060000, 0x03040000, 0x05040000, 0x06040000
# free phases at --speed 3: the pymavlink client must keep up with ~700 messages per sim second
PX4_ONBOARD_HZ = {"HEARTBEAT": 1, "SYS_STATUS": 5, "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50,
                  "GLOBAL_POSITION_INT": 50, "HIGHRES_IMU": 50, "ODOMETRY": 30, "ALTITUDE": 10,
                  "ATTITUDE_TARGET": 10, "EXTENDED_SYS_STATE": 5, "TIMESYNC": 10,
                  "SYSTEM_TIME": 1, "VFR_HUD": 10, "POSITION_TARGET_LOCAL_NED": 10}


def _rate(c: Client, name):
    ts = [t for t, _ in c.of(name)]
    return (len(ts) - 1) / (ts[-1] - ts[0]), len(ts)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("sitl_udp")
    # RTL climbs to 8 m first (cone 90 deg), so NAV_LAND reaches it in the air even if this
    # client lags behind the free-running SITL on a loaded machine
    p = SitlProcess("--lockstep", "--speed", "3", "--set", "sitl.px4.RTL_RETURN_ALT=8.0",
                    "--set", "sitl.px4.RTL_CONE_ANG=90.0", log_dir=log_dir)
    c = Client(p.ports[1], p.offboard_local)
    rec = {"log_dir": log_dir, "proc": p}
    try:
        c.until(lambda c: c.of("HEARTBEAT"), what="first heartbeat")
        c.send(c.conn.mav.heartbeat_encode(18, 8, 0, 0, 0))
        rec["hb0"] = c.of("HEARTBEAT")[0][1]
        # arming right after boot: refused
        i = len(c.rx)
        c.arm()
        c.until(lambda c: c.acks_since(i), what="arm ACK")
        rec["early_arm"] = (c.t, c.acks_since(i))
        # parameters
        i = len(c.rx)
        c.send(c.conn.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
        c.send(c.conn.mav.param_set_encode(1, 1, b"COM_DISARM_LAND", 2.0, 9))
        c.send(c.conn.mav.param_request_list_encode(1, 1))
        c.until(lambda c: any(m.param_index == m.param_count - 1 for _, m in c.of("PARAM_VALUE")),
                what="params")
        rec["params"] = [m for t, m in c.rx[i:] if m.get_type() == "PARAM_VALUE"]
        # SET_MESSAGE_INTERVAL: LOCAL_POSITION_NED at 100 Hz, then back to the default
        i = len(c.rx)
        c.cmd(511, 32.0, 10000.0)
        c.cmd(510, 32.0)
        c.until(lambda c: len(c.acks_since(i)) >= 2, what="interval ACKs")
        t0 = c.t
        c.wait_sim(t0 + 0.5)
        c.cmd(511, 32.0, 0.0)
        c.until(lambda c: len(c.acks_since(i)) >= 3, what="interval reset ACK")
        t1 = c.t - 0.03
        c.wait_sim(t1 + 1.3)
        rec["interval"] = (c.acks_since(i), [m for t, m in c.rx[i:] if m.get_type() == "MESSAGE_INTERVAL"],
                           [t for t, _ in c.of("LOCAL_POSITION_NED", t0 + 0.05, t1)],
                           [t for t, _ in c.of("LOCAL_POSITION_NED", t1 + 0.05, t1 + 1.2)])
        # a command for another system: no answer
        i = len(c.rx)
        c.cmd(512, 148.0, target=(104, 1))
        c.wait_sim(c.t + 0.5)
        rec["foreign"] = c.acks_since(i)
        # after the boot window: STANDBY; OFFBOARD while disarmed without setpoints
        c.wait_sim(4.5)
        rec["standby_hb"] = c.next_heartbeat(4.1)
        i = len(c.rx)
        c.set_mode(6, 0)
        c.until(lambda c: len(c.acks_since(i)) >= 2, what="DO_SET_MODE ACKs")
        rec["offboard_disarmed_acks"] = c.acks_since(i)
        rec["offboard_disarmed_hb"] = c.next_heartbeat(c.t)
        i = len(c.rx)
        c.arm()
        c.until(lambda c: c.acks_since(i), what="arm ACK")
        rec["arm_offboard_nostream"] = c.acks_since(i)
        # Hold, arm, OFFBOARD while armed without a stream: ACCEPTED then TEMPORARILY_REJECTED
        i = len(c.rx)
        c.set_mode(4, 3)
        c.arm()
        c.until(lambda c: len(c.acks_since(i)) >= 3, what="Hold+arm ACKs")
        # the simulation time the arm ACK carries (the latest telemetry stamp before it)
        t_arm = next(t for t, m in c.rx[i:] if m.get_type() == "COMMAND_ACK" and m.command == 400)
        rec["hold_arm_acks"] = c.acks_since(i)
        rec["armed_hold_hb"] = c.next_heartbeat(t_arm)
        i = len(c.rx)
        c.set_mode(6, 0, base=129)
        c.until(lambda c: len(c.acks_since(i)) >= 2, what="armed OFFBOARD ACKs")
        rec["armed_offboard_nostream"] = c.acks_since(i)
        # no take-off: auto-disarm COM_DISARM_PRFLT (10 s) after arming
        c.until(lambda c: any(not m.base_mode & 128 for t, m in c.of("HEARTBEAT", t_arm)),
                wall_timeout=30, what="auto-disarm without take-off")
        rec["prflt"] = (t_arm, next(t for t, m in c.of("HEARTBEAT", t_arm) if not m.base_mode & 128),
                        [(t, m.text) for t, m in c.of("STATUSTEXT", t_arm)])
        # stream (lockstep), arm, OFFBOARD, climb to 2 m and hold; junk datagrams meanwhile
        c.stream = hover(2.0)
        c.wait_sim(c.t + 0.5)
        i = len(c.rx)
        c.arm()
        c.set_mode(6, 0, base=129)
        c.until(lambda c: len(c.acks_since(i)) >= 3, what="arm+OFFBOARD ACKs")
        rec["fly_acks"] = c.acks_since(i)
        t_off = c.t
        rec["offboard_hb"] = c.next_heartbeat(t_off)
        rng = random.Random(7)
        junk = []

        def fuzz(c, lpn):
            for _ in range(5):
                d = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120)))
                c.send_raw(b"\xfd" + d if rng.random() < 0.5 else d)
                junk.append(d)
            if rng.random() < 0.1:      # an invalid setpoint: refused, never reaches the physics
                c.send(c.conn.mav.set_attitude_target_encode(lpn.time_boot_ms, 1, 1, 7,
                                                             [0.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5))
        c.before_setpoint.append(fuzz)
        c.wait_sim(t_off + 6.0)
        c.before_setpoint.clear()
        rec["junk"] = len(junk)
        rec["hold_alt"] = [-m.z for t, m in c.of("LOCAL_POSITION_NED", t_off + 4.0, t_off + 6.0)]
        # silence: the offboard-loss failsafe. LOCAL_POSITION_NED at 5 Hz first, so the lockstep
        # waits of the silent second (200 ms wall per sample at most) cost 1 s, not 6 s
        i = len(c.rx)
        c.cmd(511, 32.0, 200000.0)
        c.until(lambda c: c.acks_since(i), what="interval ACK")
        c.stream = None
        last = c.last_stamp
        c.until(lambda c: any(m.custom_mode == RTL for t, m in c.of("HEARTBEAT", last)),
                wall_timeout=30, what="failsafe heartbeat")
        rec["failsafe"] = (last, [(t, m.text) for t, m in c.of("STATUSTEXT", last)],
                           [(t, m.base_mode, m.custom_mode, m.system_status) for t, m in c.of("HEARTBEAT", last)])
        # land; touchdown; auto-disarm
        i = len(c.rx)
        c.cmd(21, *([NAN] * 7))
        t_land = c.t
        c.until(lambda c: any(not m.base_mode & 128 for t, m in c.of("HEARTBEAT", t_land)),
                wall_timeout=40, what="auto-disarm after landing")
        rec["land_ack"] = c.acks_since(i)
        rec["land"] = ([(t, m.base_mode, m.custom_mode, m.system_status) for t, m in c.of("HEARTBEAT", t_land)],
                       [(t, m.landed_state) for t, m in c.of("EXTENDED_SYS_STATE", last)],
                       [(t, m.text) for t, m in c.of("STATUSTEXT", last)], t_land)
        c.wait_sim(c.t + 1.5)
        rec["client"] = c
    finally:
        rec["rc"] = p.stop(signal.SIGINT)
        rec["sent"] = c.sent
    return rec


def test_heartbeat_identity_and_states(session):
    hb = session["hb0"]
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.mavlink_version) == (2, 12, 29, HOLD, 3)
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert session["standby_hb"].system_status == 3
    h = session["offboard_disarmed_hb"]
    assert (h.base_mode, h.custom_mode, h.system_status) == (1, OFFBOARD, 0)
    h = session["armed_hold_hb"]
    assert (h.base_mode, h.custom_mode, h.system_status) == (157, HOLD, 4)
    h = session["offboard_hb"]
    assert (h.base_mode, h.custom_mode, h.system_status) == (145, OFFBOARD, 4)


def test_arming_and_offboard_rules_acks(session):
    t, acks = session["early_arm"]
    assert t < 4.0 and acks == [(400, 1, 245, 191)]
    assert session["offboard_disarmed_acks"] == [(176, 0, 245, 191)] * 2
    assert session["arm_offboard_nostream"] == [(400, 1, 245, 191)]
    assert session["hold_arm_acks"] == [(176, 0, 245, 191), (176, 0, 245, 191), (400, 0, 245, 191)]
    assert session["armed_offboard_nostream"] == [(176, 0, 245, 191), (176, 1, 245, 191)]
    assert session["fly_acks"] == [(400, 0, 245, 191), (176, 0, 245, 191), (176, 0, 245, 191)]
    assert session["foreign"] == []


def test_parameter_round_trip(session):
    pv = session["params"]
    first = pv[0]
    assert (first.param_id, first.param_value, first.param_type) == ("COM_OF_LOSS_T", 1.0, 9)
    assert (pv[1].param_id, pv[1].param_value) == ("COM_DISARM_LAND", 2.0)
    lst = pv[2:]
    count = lst[0].param_count
    names = [m.param_id for m in lst]
    assert len(lst) == count + 1 and names[0] == "_HASH_CHECK"        # PX4: the hash first
    for n in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT",
              "MPC_THR_HOVER", "ATC_ALPHA_R", "ATC_C1_Y"):
        assert n in names


def test_set_message_interval_changes_the_rate(session):
    acks, mi, fast, default = session["interval"]
    assert acks[:2] == [(511, 0, 245, 191), (510, 0, 245, 191)] and acks[-1] == (511, 0, 245, 191)
    assert [(m.message_id, m.interval_us) for m in mi] == [(32, 10000)]
    assert len(fast) >= 21 and (len(fast) - 1) / (fast[-1] - fast[0]) == pytest.approx(100.0, rel=0.1)
    assert len(default) >= 21 and (len(default) - 1) / (default[-1] - default[0]) == pytest.approx(30.0, rel=0.1)


def test_message_rates_match_px4_defaults(session):
    c = session["client"]
    for name, hz in PX4_ONBOARD_HZ.items():
        r, n = _rate(c, name)
        assert n - 1 >= 20, (name, n)
        assert r == pytest.approx(hz, rel=0.10), (name, r)


def test_auto_disarm_without_takeoff(session):
    t_arm, t_dis, texts = session["prflt"]
    ev = [t for t, text in texts if "no take-off" in text]
    assert len(ev) == 1 and ev[0] - t_arm == pytest.approx(10.0, abs=0.05)
    assert 0.0 <= t_dis - ev[0] <= 1.0 + 0.02        # shown by the next 1 Hz heartbeat


def test_flight_and_offboard_loss_failsafe(session):
    alt = session["hold_alt"]
    assert min(alt) > 1.5 and max(alt) < 2.5
    last, texts, hbs = session["failsafe"]
    ev = [t for t, text in texts if "Failsafe" in text]
    assert len(ev) == 1
    assert 1.0 <= ev[0] - last <= 1.6, ev[0] - last
    before = [h for h in hbs if h[0] < ev[0]]
    after = [h for h in hbs if h[0] >= ev[0]]
    assert all(h[2] == OFFBOARD for h in before)
    assert after[0][1:] == (157, RTL, 5) and after[0][0] - ev[0] <= 1.0 + 0.02


def test_land_and_auto_disarm_after_touchdown(session):
    assert session["land_ack"] == [(21, 0, 245, 191)]
    hbs, ess, texts, t_land = session["land"]
    assert any(h[2] == LAND and h[3] == 4 for h in hbs), (t_land, hbs, texts)
    t_ground = next(t for t, s in ess if s == 1 and t > t_land)
    t_dis = next(t for t, text in texts if "auto-disarm: landed" in text)
    assert t_dis - t_ground == pytest.approx(2.0, abs=0.25)    # ON_GROUND reported at 5 Hz
    assert hbs[-1][1:] == (17, OFFBOARD, 0)


def test_clean_exit_counters_and_logs(session):
    assert session["rc"] == 0
    p = session["proc"]
    line = [l for l in p.out.splitlines() if l.startswith("plant-sitl stopped")]
    assert line, p.out + p.err
    m = re.search(r"offboard: datagrams=(\d+) frames_ok=(\d+)", line[0])
    datagrams, frames_ok = int(m.group(1)), int(m.group(2))
    assert datagrams == session["sent"]                  # every datagram we sent was counted
    assert frames_ok <= datagrams - session["junk"] // 2
    d = session["log_dir"]
    metrics = json.loads((d / "sitl_metrics.json").read_text())
    link = metrics["links"]["offboard"]
    assert link["datagrams"] == datagrams
    assert link["bytes"] == link["bytes_ok"] + link["bytes_rejected"] + link["bytes_discarded"]
    assert metrics["counters"]["refused_setpoints"] >= 1
    assert metrics["max_altitude_m"] > 1.5 and metrics["flight_time_s"] > 5.0
    tr = np.load(d / "truth.npz")
    n = len(tr["t_s"])
    assert n > 100 and tr["pos_ned_m"].shape == (n, 3) and tr["q_ned_frd"].shape == (n, 4)
    assert tr["armed"].any() and set(np.unique(tr["nav_state"])) >= {OFFBOARD, RTL}
    np.testing.assert_array_equal(tr["time_boot_ms"], np.round(tr["t_s"] * 1e3).astype(np.int64))
    assert not (d / "sitl.tlog").exists()
    recs = list(read_tlog(d / "sitl-offboard.tlog"))
    assert len(recs) > 1000
    srcs = {pkt[5] for _, pkt in recs if pkt[0] == 0xFD}
    assert {1, 245} <= srcs                              # both directions
    # one tlog per link: each holds its own link's frames only, so the SITL's outgoing
    # sequence numbers run without a gap (pymavlink's mavloss reads 0 %), as many as the
    # link encoded; the GCS link (nobody listening) sent only its heartbeats and STATUSTEXT
    for name in ("offboard", "gcs"):
        out = [pkt for _, pkt in read_tlog(d / f"sitl-{name}.tlog") if pkt[0] == 0xFD and pkt[5] == 1]
        assert len(out) == metrics["links"][name]["sent_frames"] > 0, name
        seqs = [pkt[4] for pkt in out]
        assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:])), name
    from offboard.logtools import inspect_tlog
    summary = inspect_tlog(d / "sitl-offboard.tlog")     # offboard inspect: no frame missing
    assert {(sy["sysid"], sy["seq_lost"]) for sy in summary["systems"]} == {(1, 0), (245, 0)}
    gcs = [pkt for _, pkt in read_tlog(d / "sitl-gcs.tlog")]
    assert {pkt[7] | pkt[8] << 8 for pkt in gcs} == {0, 253}     # msgid (low bytes)
