"""The autopilot's PX4 behaviour, sans-I/O in simulation time (deterministic)."""
import math

import numpy as np
import pytest

from .harness import NAN, Harness, sitl_config

OFFBOARD, HOLD, RTL, LAND, TAKEOFF = 0x00060000, 0x03040000, 0x05040000, 0x06040000, 0x02040000


def _fly_offboard(h, climb_to=2.0, hold_until=None):
    """Stream attitude setpoints, arm, OFFBOARD, climb to ``climb_to`` metres."""
    h.run(4.2)
    stream = lambda h: h.attitude(h.hover_thrust(climb_to))
    h.run(h.t + 0.5, each=stream)
    h.arm()
    h.set_mode(6, 0, base=129)
    h.run(hold_until or h.t + 6.0, each=stream)


def test_boot_identity_and_arming_refused_after_boot():
    h = Harness()
    h.run(1.0)
    hb = h.of("HEARTBEAT")[0].msg
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (2, 12, 3)
    assert hb.base_mode == 29 and hb.custom_mode == HOLD and hb.system_status == 0   # UNINIT
    assert h.of("HEARTBEAT")[0].msg.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    h.arm()
    assert h.acks()[-1] == (400, 1, 245, 191)              # TEMPORARILY_REJECTED, to the sender
    assert "Arming denied" in h.texts()[-1][1]
    h.run(4.5)
    assert h.heartbeats()[-1][3] == 3                      # STANDBY once arming would pass
    h.arm()
    assert h.acks()[-1] == (400, 0, 245, 191)
    h.run(5.6)
    t, base, custom, status = h.heartbeats()[-1]
    assert (base, custom, status) == (157, HOLD, 4)


def test_sys_status_reports_the_pre_arm_check_in_health_as_px4_does():
    """The sensor bits a genuine PX4 SIH sends (daemon_helix_default/flight.tlog), with the
    pre-arm check (MAVSDK's health.is_armable) in the health field alone, set while arming
    would pass (after 4 s of boot here)."""
    h = Harness()
    h.run(4.5)
    ss = [(m.t, m.msg) for m in h.of("SYS_STATUS")]
    assert ss and all((m.onboard_control_sensors_present, m.onboard_control_sensors_enabled)
                      == (0x0300402F, 0x0301402F) for _, m in ss)
    prearm = [(t, bool(m.onboard_control_sensors_health & 0x10000000)) for t, m in ss]
    assert all(not p for t, p in prearm if t < 3.9) and prearm[-1][1]
    assert ss[-1][1].onboard_control_sensors_health == 0x1320C83F


def test_offboard_rules_disarmed_and_armed():
    h = Harness()
    h.run(4.5)
    # disarmed: OFFBOARD accepted without setpoints (two ACCEPTED), then arming refused
    n = len(h.acks())
    h.set_mode(6, 0)
    assert h.acks()[n:] == [(176, 0, 245, 191), (176, 0, 245, 191)]
    h.run(5.6)
    assert h.heartbeats()[-1][1:] == (1, OFFBOARD, 0)     # OFFBOARD, UNINIT; no setpoint yet
    h.arm()
    assert h.acks()[-1][:2] == (400, 1)
    # armed in Hold, OFFBOARD without a stream: ACCEPTED then TEMPORARILY_REJECTED
    h.set_mode(4, 3)
    h.arm()
    assert h.acks()[-1][:2] == (400, 0)
    n = len(h.acks())
    h.set_mode(6, 0, base=129)
    assert [a[:2] for a in h.acks()[n:]] == [(176, 0), (176, 1)]
    # with a fresh stream it is accepted
    h.run(h.t + 0.3, each=lambda h: h.attitude(0.3))
    n = len(h.acks())
    h.set_mode(6, 0, base=129)
    assert [a[:2] for a in h.acks()[n:]] == [(176, 0), (176, 0)]
    h.run(h.t + 1.05, each=lambda h: h.attitude(0.3))
    assert h.heartbeats()[-1][1:3] == (145, OFFBOARD)


def test_commands_to_other_systems_get_no_answer_and_unknown_get_unsupported():
    h = Harness()
    h.run(0.5)
    n = len(h.acks())
    h.cmd(512, 148.0, target=(104, 1))
    h.cmd(400, 1.0, target=(2, 1))
    h.run(1.0)
    assert h.acks()[n:] == []
    assert h.srv.counters["foreign_target"] == 2
    h.cmd(31000, 1.0)
    assert h.acks()[-1] == (31000, 3, 245, 191)
    # REQUEST_MESSAGE AUTOPILOT_VERSION: ACK then the message, honest capabilities
    h.cmd(512, 148.0)
    assert h.acks()[-1] == (512, 0, 245, 191)
    av = h.of("AUTOPILOT_VERSION")[-1].msg
    assert av.capabilities & 64 and av.capabilities & 128 and av.capabilities & 8192
    assert av.capabilities & 4 and av.capabilities & 16384        # MISSION_INT, MISSION_FENCE
    assert not av.capabilities & (1 | 32 | 131072)           # no float missions, FTP, rally
    # MISSION_REQUEST_LIST -> MISSION_COUNT 0
    h.send(h.mav.mission_request_list_encode(1, 1, 0))
    mc = h.of("MISSION_COUNT")[-1].msg
    assert (mc.count, mc.target_system, mc.target_component) == (0, 245, 191)
    # PING request -> reply addressed to the sender
    h.send(h.mav.ping_encode(123456, 7, 0, 0))
    p = [r.msg for r in h.of("PING") if r.msg.target_system == 245][-1]
    assert (p.time_usec, p.seq, p.target_component) == (123456, 7, 191)
    # TIMESYNC request -> tc1 = sim time ns, ts1 mirrored
    h.send(h.mav.timesync_encode(0, 987654321))
    ts = [r.msg for r in h.of("TIMESYNC") if r.msg.ts1 == 987654321][-1]
    assert ts.tc1 == pytest.approx(h.t * 1e9, abs=2e6)


def test_offboard_loss_failsafe_timing_and_auto_disarm_after_land():
    h = Harness()
    _fly_offboard(h, 2.0)
    last_sp = h.t
    lpn = h.last[("offboard", "LOCAL_POSITION_NED")]
    assert -lpn.z == pytest.approx(2.0, abs=0.3)
    h.run(last_sp + 3.0)
    ev = [t for t, text in h.texts(last_sp) if "Failsafe" in text]
    assert len(ev) == 1
    dt = ev[0] - last_sp
    assert 1.0 <= dt <= 1.6, dt
    hb_after = [b for b in h.heartbeats(ev[0])][0]
    assert hb_after[2] == RTL and hb_after[3] == 5 and hb_after[0] - ev[0] <= 1.0 + 1e-6
    assert all(b[2] == OFFBOARD for b in h.heartbeats(last_sp) if b[0] < ev[0])
    # land; measure touchdown -> disarm
    h.cmd(21, *([NAN] * 7))
    assert h.acks()[-1][:2] == (21, 0)
    h.run(h.t + 12.0)
    ess = h.of("EXTENDED_SYS_STATE", since=last_sp)
    on_ground = [r.t for r in ess if r.msg.landed_state == 1]
    disarm = [t for t, text in h.texts(last_sp) if "auto-disarm: landed" in text]
    assert on_ground and len(disarm) == 1
    assert disarm[0] - on_ground[0] == pytest.approx(2.0, abs=0.25)
    hb = h.heartbeats(disarm[0])[0]
    assert hb[1:] == (17, OFFBOARD, 0)           # as PX4 main: back to OFFBOARD, UNINIT
    assert h.srv.vehicle.x[2] == 0.0             # on the ground, not below it


def test_auto_disarm_without_takeoff():
    h = Harness()
    h.run(4.5)
    h.arm()
    t_arm = h.t
    h.run(t_arm + 12.0)
    dis = [t for t, text in h.texts(t_arm) if "no take-off" in text]
    assert len(dis) == 1 and dis[0] - t_arm == pytest.approx(10.0, abs=0.02)
    assert h.srv.ap.armed is False


def test_refused_setpoints_do_not_keep_offboard_alive():
    h = Harness()
    _fly_offboard(h, 1.5)
    refused0 = h.srv.counters["refused_setpoints"]
    t0 = h.t
    bad = [lambda h: h.attitude(NAN), lambda h: h.attitude(0.5, q=(0.0, 0.0, 0.0, 0.0)),
           lambda h: h.attitude(0.5, q=(1.01, 0.0, 0.0, 0.0)), lambda h: h.attitude(1.5)]
    i = [0]

    def feed(h):
        bad[i[0] % 4](h)
        i[0] += 1
    h.run(t0 + 2.5, each=feed)
    assert h.srv.counters["refused_setpoints"] - refused0 == i[0]
    assert set(h.srv.refused_reasons) >= {"thrust", "q_norm"}
    assert h.srv.ap.failsafe is not None and h.srv.ap.nav_state == (4, 5)
    # the physics kept the last valid setpoint: no NaN reached it
    assert h.srv.vehicle.finite()


def test_takeoff_land_speeds_and_hold():
    # landing profile compressed (PX4's shape: fast above MPC_LAND_ALT1, slow below ALT2)
    h = Harness(sitl_config("sitl.px4.MPC_LAND_ALT1=4.0", "sitl.px4.MPC_LAND_ALT2=2.0"))
    h.run(4.5)
    h.cmd(22, *([NAN] * 7))
    assert h.acks()[-1][:2] == (22, 0)
    h.arm()
    h.run(h.t + 6.0)
    x = h.srv.vehicle.x
    assert x[2] == pytest.approx(2.5, abs=0.2)                    # MIS_TAKEOFF_ALT
    assert h.heartbeats()[-1][2] == HOLD                          # then Hold
    # climb higher with DO_REPOSITION-free means: TAKEOFF to 12 m via NAV_TAKEOFF p7 (AMSL)
    h.cmd(22, NAN, NAN, NAN, NAN, NAN, NAN, 488.0 + 8.0)
    h.run(h.t + 6.0)
    assert h.srv.vehicle.x[2] == pytest.approx(8.0, abs=0.3)
    h.set_mode(4, 6)
    zs, ts = [], []
    h.run(h.t + 13.0, every_s=0.1, each=lambda h: (zs.append(h.srv.vehicle.x[2]), ts.append(h.t)))
    zs, ts = np.array(zs), np.array(ts)
    v = -np.diff(zs) / np.diff(ts)
    fast = v[(zs[1:] > 4.5) & (zs[1:] < 6.0)]
    slow = v[(zs[1:] > 0.3) & (zs[1:] < 1.7)]
    assert np.median(fast) == pytest.approx(1.5, abs=0.15)        # MPC_Z_V_AUTO_DN
    assert np.median(slow) == pytest.approx(0.7, abs=0.1)         # MPC_LAND_SPEED
    assert zs.min() == 0.0 and h.srv.ap.armed is False            # landed and auto-disarmed


def test_disarm_refused_in_air_unless_forced_and_ground_contact_when_disarmed():
    h = Harness()
    _fly_offboard(h, 2.0)
    h.disarm()
    assert h.acks()[-1][:2] == (400, 1)
    h.disarm(force=True)
    assert h.acks()[-1][:2] == (400, 0)
    h.run(h.t + 3.0)
    assert h.srv.vehicle.x[2] == 0.0 and h.srv.vehicle.on_ground
    assert h.heartbeats()[-1][1] & 128 == 0


def test_param_round_trip_and_bytewise_int():
    import struct
    h = Harness()
    h.run(0.2)
    for name in (b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"COM_DISARM_LAND", b"COM_DISARM_PRFLT",
                 b"MPC_THR_HOVER", b"ATC_C1_R"):
        h.send(h.mav.param_request_read_encode(1, 1, name, -1))
    pv = {r.msg.param_id: r.msg for r in h.of("PARAM_VALUE")}
    assert pv["COM_OF_LOSS_T"].param_value == pytest.approx(1.0) and pv["COM_OF_LOSS_T"].param_type == 9
    assert pv["COM_OBL_RC_ACT"].param_type == 6
    assert struct.unpack("<i", struct.pack("<f", pv["COM_OBL_RC_ACT"].param_value))[0] == 0
    assert pv["ATC_C1_R"].param_value == pytest.approx(40.0)
    h.send(h.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 2.5, 9))
    assert h.of("PARAM_VALUE")[-1].msg.param_value == pytest.approx(2.5)
    assert h.srv.ap.p["COM_OF_LOSS_T"] == 2.5
    h.send(h.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 99.0, 9))     # out of range: kept
    assert h.of("PARAM_VALUE")[-1].msg.param_value == pytest.approx(2.5)
    n = len(h.of("PARAM_VALUE"))
    h.send(h.mav.param_request_list_encode(1, 1))
    h.run(h.t + 0.2)
    lst = h.of("PARAM_VALUE")[n:]
    count = lst[0].msg.param_count
    assert len(lst) == count + 1 and lst[0].msg.param_id == "_HASH_CHECK"     # PX4: hash first
    assert [r.msg.param_index for r in lst[1:]] == list(range(count))


def test_ftp_requests_get_a_nak_so_clients_fall_back():
    h = Harness()
    h.run(0.2)
    req = (7).to_bytes(2, "little") + bytes([0, 4, 0, 0, 0, 0]) + (0).to_bytes(4, "little") + b"@PARAM/param.pck"
    h.send(h.mav.file_transfer_protocol_encode(0, 1, 1, list(req.ljust(251, b"\0"))))
    r = h.of("FILE_TRANSFER_PROTOCOL")[-1].msg
    p = bytes(r.payload)
    assert (r.target_system, r.target_component) == (245, 191)
    assert int.from_bytes(p[0:2], "little") == 8                  # seq + 1
    assert (p[3], p[4], p[5], p[12]) == (129, 1, 4, 7)            # NAK, size 1, req OpenFileRO, UnknownCommand
    # one for another vehicle gets no answer and is counted as foreign, as every such message
    n, foreign = len(h.of("FILE_TRANSFER_PROTOCOL")), h.srv.counters["foreign_target"]
    h.send(h.mav.file_transfer_protocol_encode(0, 7, 1, list(req.ljust(251, b"\0"))))
    assert len(h.of("FILE_TRANSFER_PROTOCOL")) == n
    assert h.srv.counters["foreign_target"] == foreign + 1 and h.srv.counters["ftp_nak"] == 1
