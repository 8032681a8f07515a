"""The SITL against genuine PX4: the companion side of tests/data/px4_sih_sitl_offboard_attitude
.tlog is replayed into the sans-I/O server with its recorded timing (mapped onto the vehicle's
clock), and what the SITL answers is compared, phase by phase, with what PX4 answered.

The airframe is set to PX4's SIH quadrotor (1 kg, 4 x 5 N, linear drag 1 N/(m/s), the
inertias of SIH_I*), so the recorded open-loop thrusts fly it through the same phases."""
from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from offboard.transport.codec import MavCodec
from offboard.transport.tlog import read_tlog

from .harness import REPO, Harness, sitl_config

TLOG = REPO / "tests" / "data" / "px4_sih_sitl_offboard_attitude.tlog"
SIH = ["sitl.sysid=4", "plant.mass_kg=1.0", "plant.rotor_thrust_max_n=5.0",
       "plant.thrust_model.kind=rotor_max", "plant.drag_lin_n_s_m=[1.0, 1.0, 1.0]",
       "plant.inertia_kg_m2=[0.025, 0.025, 0.030]"]
OFFBOARD, HOLD, RTL, LAND = 0x00060000, 0x03040000, 0x05040000, 0x06040000
RATE_IDS = ("ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "GLOBAL_POSITION_INT",
            "ODOMETRY", "TIMESYNC", "ALTITUDE", "ATTITUDE_TARGET", "VFR_HUD", "SYS_STATUS",
            "EXTENDED_SYS_STATE", "HEARTBEAT", "SYSTEM_TIME")


class Side:
    """One side's messages as (vehicle time s, msg)."""

    def __init__(self, items):
        self.items = items

    def of(self, name, t0=-math.inf, t1=math.inf):
        return [(t, m) for t, m in self.items if m.get_type() == name and t0 <= t < t1]

    def acks(self):
        return [(m.command, m.result, m.target_system, m.target_component)
                for _, m in self.of("COMMAND_ACK")]

    def hb_runs(self):
        runs = []
        for t, m in self.of("HEARTBEAT"):
            k = (m.base_mode, m.custom_mode, m.system_status)
            if not runs or runs[-1][1] != k:
                runs.append((t, k))
        return runs


def rate(side: Side, name, t0, t1, boot_ms=True):
    ms = [m.time_boot_ms / 1e3 if boot_ms and hasattr(m, "time_boot_ms") else t
          for t, m in side.of(name, t0, t1)]
    if len(ms) < 3:
        return 0.0
    return (len(ms) - 1) / (ms[-1] - ms[0])


@pytest.fixture(scope="module")
def sessions():
    codec = MavCodec(0, 0)
    recs = []
    for t_us, pkt in read_tlog(TLOG):
        for m in codec.decode(pkt):
            recs.append((t_us, pkt, m))
    w0 = recs[0][0]
    # the vehicle's clock against the recording's: fit time_boot = a t_wall + b on ATTITUDE
    tw = np.array([(t - w0) / 1e6 for t, _, m in recs if m.get_srcSystem() == 4 and m.get_type() == "ATTITUDE"])
    tb = np.array([m.time_boot_ms / 1e3 for t, _, m in recs if m.get_srcSystem() == 4 and m.get_type() == "ATTITUDE"])
    a, b = np.polyfit(tw, tb, 1)
    # The SITL boots at the instant that puts its 1 Hz heartbeat (at whole seconds of its
    # clock) in PX4's heartbeat phase; both sides are then compared on the SITL's clock.
    hb0 = next(a * (t - w0) / 1e6 + b for t, _, m in recs
               if m.get_srcSystem() == 4 and m.get_type() == "HEARTBEAT")
    b -= hb0 % 1.0
    to_boot = lambda t_us: a * (t_us - w0) / 1e6 + b
    px4 = Side([(to_boot(t), m) for t, _, m in recs if m.get_srcSystem() == 4])
    companion = [(to_boot(t), pkt, m) for t, pkt, m in recs if m.get_srcSystem() == 245]
    h = Harness(sitl_config(*SIH))
    for t, pkt, m in companion:
        h.run(t, every_s=0.002)
        h.send_raw(pkt)
    h.run(to_boot(recs[-1][0]) + 0.05, every_s=0.002)
    sitl = Side([(r.t, r.msg) for r in h.rx if r.link == "offboard"])
    sp = [t for t, _, m in companion if m.get_type() == "SET_ATTITUDE_TARGET"]
    # PX4 main reports the failsafe as EVENT (410, unknown to pymavlink's common dialect):
    # read its event_time_boot_ms from the raw frames (payload: id u32, time_boot_ms u32, ...)
    events = []
    for t_us, pkt in read_tlog(TLOG):
        if pkt[0] == 0xFD and pkt[5] == 4 and (pkt[7] | pkt[8] << 8 | pkt[9] << 16) == 410:
            events.append(int.from_bytes(pkt[14:18], "little") / 1e3 - (hb0 % 1.0))
    return {"px4": px4, "sitl": sitl, "h": h, "companion": companion, "last_sp": sp[-1],
            "first_sp": sp[0], "speed": a, "px4_events": events}


def test_recording_mapped_onto_the_vehicle_clock(sessions):
    assert sessions["speed"] == pytest.approx(0.98, abs=0.01)       # SOURCES.md: 0.98x


def test_ack_sequence_results_and_targets(sessions):
    px4, sitl = sessions["px4"].acks(), sessions["sitl"].acks()
    assert len(px4) == 15
    assert sitl == px4


def test_heartbeat_phases(sessions):
    px4 = [k for _, k in sessions["px4"].hb_runs()]
    sitl = [k for _, k in sessions["sitl"].hb_runs()]
    # boot Hold UNINIT -> STANDBY -> OFFBOARD (no setpoint yet, base 1) -> armed Hold ->
    # armed OFFBOARD -> RTL CRITICAL -> LAND ACTIVE -> OFFBOARD UNINIT after the auto-disarm
    assert px4 == [(29, HOLD, 0), (29, HOLD, 3), (1, OFFBOARD, 0), (157, HOLD, 4),
                   (145, OFFBOARD, 4), (157, RTL, 5), (157, LAND, 4), (17, OFFBOARD, 0)]
    assert sitl == px4


def test_offboard_loss_timing(sessions):
    last = sessions["last_sp"]
    first_rtl = {}
    for name in ("px4", "sitl"):
        first_rtl[name] = next(t for t, k in sessions[name].hb_runs() if k[1] == RTL) - last
    # PX4: shown by the first heartbeat 1.5 s after the last setpoint
    assert 1.0 <= first_rtl["px4"] <= 2.6
    assert 1.0 <= first_rtl["sitl"] <= 2.6
    assert abs(first_rtl["sitl"] - first_rtl["px4"]) <= 1.0
    ev = [e.t_s for e in sessions["h"].srv.ap.events if "Failsafe" in e.text]
    assert len(ev) == 1 and 1.0 <= ev[0] - last <= 1.6
    # PX4's own failsafe EVENT: the first event after the last setpoint
    px4_ev = min(t for t in sessions["px4_events"] if t > last)
    assert px4_ev - last == pytest.approx(1.037, abs=0.01)
    assert ev[0] - last == pytest.approx(px4_ev - last, abs=0.03)


def test_bad_setpoints_keep_offboard_like_px4(sessions):
    h = sessions["h"]
    assert h.srv.refused_reasons == {"thrust": 3, "q_norm": 3}
    for name in ("px4", "sitl"):
        modes = {m.custom_mode for _, m in sessions[name].of("HEARTBEAT", 19.0, sessions["last_sp"])}
        assert modes == {OFFBOARD}, name


def test_auto_disarm_after_touchdown(sessions):
    gaps = {}
    for name in ("px4", "sitl"):
        side = sessions[name]
        t_land = [t for t, m in side.of("EXTENDED_SYS_STATE", sessions["last_sp"]) if m.landed_state == 1]
        t_dis = [t for t, m in side.of("HEARTBEAT", sessions["last_sp"]) if not m.base_mode & 128]
        assert t_land and t_dis, name
        gaps[name] = t_dis[0] - t_land[0]
    # PX4: ON_GROUND at 30.1 s, disarmed heartbeat at 32.6 s (COM_DISARM_LAND 2 s + heartbeat)
    for g in gaps.values():
        assert 2.0 - 0.25 <= g <= 2.0 + 1.25
    assert abs(gaps["sitl"] - gaps["px4"]) <= 1.0


def test_params_ping_version_interval_answers(sessions):
    def answers(side):
        pv = [(m.param_id, round(m.param_value, 6), m.param_type) for t, m in side.of("PARAM_VALUE", 1.0)]
        pings = [(m.time_usec, m.seq, m.target_system, m.target_component)
                 for _, m in side.of("PING") if m.target_system]
        mi = [(m.message_id, m.interval_us) for _, m in side.of("MESSAGE_INTERVAL")]
        return pv, pings, mi, len(side.of("AUTOPILOT_VERSION"))
    px4, sitl = answers(sessions["px4"]), answers(sessions["sitl"])
    assert px4[0][-4:] == [("COM_OF_LOSS_T", 1.0, 9), ("COM_OBL_RC_ACT", 0.0, 6),
                           ("COM_DISARM_LAND", 2.0, 9), ("COM_DISARM_LAND", 2.0, 9)]
    assert sitl[0] == px4[0][-4:]
    assert sitl[1] == px4[1] and len(px4[1]) == 2
    assert sitl[2] == px4[2] == [(32, 10000)]
    assert sitl[3] == px4[3] == 1


def test_telemetry_rates_match_px4(sessions):
    lo, hi = 12.0, 21.0       # armed, flying, default intervals
    for name in RATE_IDS:
        r_px4 = rate(sessions["px4"], name, lo, hi)
        r_sitl = rate(sessions["sitl"], name, lo, hi)
        assert r_sitl == pytest.approx(r_px4, rel=0.10), (name, r_px4, r_sitl)
    # LOCAL_POSITION_NED: 100 Hz after SET_MESSAGE_INTERVAL, 30 Hz after the reset to default
    for name in ("px4", "sitl"):
        assert rate(sessions[name], "LOCAL_POSITION_NED", 6.6, 8.4) == pytest.approx(100.0, rel=0.1)
        assert rate(sessions[name], "LOCAL_POSITION_NED", 12.0, 21.0) == pytest.approx(30.0, rel=0.1)


def test_flight_phases_altitude(sessions):
    """The open-loop thrusts of the recording fly the SIH-like plant through PX4's phases."""
    def up(side, t0, t1):
        return [-m.z for t, m in side.of("LOCAL_POSITION_NED", t0, t1)]
    for name in ("px4", "sitl"):
        side = sessions[name]
        assert max(up(side, 12.0, 15.0)) > 1.0, name              # the 0.7-thrust climb
        hold = up(side, 16.0, 21.0)
        assert 0.3 < min(hold) and max(hold) < 4.0, name           # altitude hold
        assert max(up(side, 32.9, 34.5)) < 0.5, name               # on the ground at the end
