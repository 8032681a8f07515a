"""AUTO.MISSION, geofence, go-to, orbit, speed/home, reboot, manual control and global /
acceleration offboard setpoints, flown sans-I/O in simulation time (deterministic)."""
import math

import pytest

from plant_sitl import mission as mp
from plant_sitl import navigator as nv

from .harness import NAN, Harness, sitl_config

HOLD, MISSION, RTL, ORBIT, POSCTL, OFFBOARD = 0x03040000, 0x04040000, 0x05040000, 0x01030000, 0x00030000, 0x00060000


def _home(h):
    c = h.cfg.sitl.home
    return c.lat_deg, c.lon_deg, c.alt_m


def _wp(h, seq, north_m, east_m, up_m, cmd=mp.NAV_WAYPOINT, p1=0.0, p2=1.0, frame=mp.FRAME_GLOBAL_REL_INT):
    lat, lon = h.srv.ap.proj.reproject(north_m, east_m)
    return (seq, frame, cmd, 0, 1, p1, p2, 0.0, NAN, int(round(lat * 1e7)), int(round(lon * 1e7)),
            float(up_m), mp.MISSION)


def _upload(h, items, mt=mp.MISSION, link="gcs"):
    mav = h.cli[link].mav
    h.send(mav.mission_count_encode(1, 1, len(items), mt), link)
    for it in items:
        h.send(mav.mission_item_int_encode(1, 1, *it[:12], mt), link)
    ack = h.of("MISSION_ACK", link)[-1].msg
    return ack.type


def _ned(h):
    m = h.last[("offboard", "LOCAL_POSITION_NED")]
    return m.x, m.y, m.z


def _mode(h):
    return h.last[("offboard", "HEARTBEAT")].custom_mode


def _airborne(h, up_m=10.0):
    """Arm in Hold and take off to ``up_m`` (NAV_TAKEOFF, AMSL altitude)."""
    h.send(h.cli["gcs"].mav.heartbeat_encode(6, 8, 0, 0, 0, 3), "gcs")
    h.run(4.5)
    h.arm()
    h.cmd(22, NAN, NAN, NAN, NAN, NAN, NAN, _home(h)[2] + up_m)
    h.run(h.t + 12.0)
    assert abs(-_ned(h)[2] - up_m) < 0.5 and _mode(h) == HOLD


def test_mission_three_waypoints_then_rtl_with_item_reached_and_current():
    h = Harness()
    h.send(h.cli["gcs"].mav.heartbeat_encode(6, 8, 0, 0, 0, 3), "gcs")
    items = [_wp(h, 0, 0, 0, 8, mp.NAV_TAKEOFF), _wp(h, 1, 20, 0, 8), _wp(h, 2, 20, 15, 10),
             _wp(h, 3, 0, 15, 10, p1=1.0), (4, mp.FRAME_MISSION, mp.NAV_RTL, 0, 1, 0, 0, 0, 0, 0, 0, 0.0, 0)]
    assert _upload(h, items) == mp.ACCEPTED
    # GIVEN a valid mission WHEN MISSION is selected and the vehicle armed THEN it flies it
    h.run(4.5)
    h.set_mode(4, 4)
    h.arm()
    assert h.acks()[-1][:2] == (400, 0)
    closest = {1: 1e9, 2: 1e9, 3: 1e9}
    targets = {1: (20, 0, -8), 2: (20, 15, -10), 3: (0, 15, -10)}

    def watch(h):
        p = _ned(h)
        for k, (n, e, d) in targets.items():
            closest[k] = min(closest[k], math.dist(p, (n, e, d)))
    h.run(h.t + 60.0, each=watch)
    reached = [r.msg.seq for r in h.of("MISSION_ITEM_REACHED", "gcs")]
    assert [s for i, s in enumerate(reached) if i == 0 or reached[i - 1] != s][:5] == [0, 1, 2, 3, 4]
    assert all(closest[k] < 1.0 + 0.8 for k in closest), closest       # param2 = 1 m, NAV_MC_ALT_RAD
    cur = [r.msg for r in h.of("MISSION_CURRENT", "gcs")]
    assert cur and cur[-1].total == 5
    # the RTL item: home, landed, auto-disarmed
    assert not h.srv.ap.armed
    n, e, d = _ned(h)
    assert math.hypot(n, e) < 1.0 and abs(d) < 0.3


def test_pause_holds_where_it_is_and_resume_goes_on():
    h = Harness()
    _airborne(h)
    assert _upload(h, [_wp(h, 0, 60, 0, 10), _wp(h, 1, 60, 30, 10)]) == mp.ACCEPTED
    h.set_mode(4, 4, base=129)
    h.run(h.t + 4.0)
    n0 = _ned(h)[0]
    assert 5.0 < n0 < 50.0 and _mode(h) == MISSION
    # MAVSDK pause_mission = DO_SET_MODE Hold: it stops and stays
    h.set_mode(4, 3, base=129)
    h.run(h.t + 4.0)
    p1 = _ned(h)
    h.run(h.t + 3.0)
    assert math.dist(p1, _ned(h)) < 0.3 and _mode(h) == HOLD
    cur = h.of("MISSION_CURRENT", "gcs")[-1].msg
    assert (cur.seq, cur.mission_state) == (0, nv.MS_PAUSED)
    # DO_PAUSE_CONTINUE 1 resumes the same item
    h.cmd(193, 1.0)
    assert h.acks()[-1][:2] == (193, 0)
    h.run(h.t + 25.0)
    assert [r.msg.seq for r in h.of("MISSION_ITEM_REACHED", "gcs")][:1] == [0]
    assert math.dist(_ned(h), (60, 30, -10)) < 1.8
    # DO_PAUSE_CONTINUE 0 pauses (Hold)
    h.cmd(193, 0.0)
    assert h.acks()[-1][:2] == (193, 0)
    h.run(h.t + 1.1)
    assert _mode(h) == HOLD


def test_mission_start_arms_and_flies_and_is_denied_without_a_mission():
    h = Harness()
    h.run(4.5)
    h.cmd(300, 0.0, 0.0)
    assert h.acks()[-1][:2] == (300, 2)                  # DENIED: no valid mission
    assert _upload(h, [_wp(h, 0, 10, 0, 5)], link="offboard") == mp.ACCEPTED
    h.cmd(300, 0.0, 0.0)
    assert h.acks()[-1][:2] == (300, 0)
    h.run(h.t + 15.0)
    assert h.srv.ap.armed and _mode(h) == MISSION
    # no take-off item: the vertical take-off first, then the waypoint
    assert math.dist(_ned(h), (10, 0, -5)) < 1.8


def test_geofence_breach_takes_gf_action_hold():
    h = Harness()
    _airborne(h)
    lat, lon = h.srv.ap.proj.reproject(0.0, 0.0)
    circle = [(0, mp.FRAME_GLOBAL_INT, mp.FENCE_CIRCLE_IN, 0, 1, 15.0, 0, 0, 0,
               int(round(lat * 1e7)), int(round(lon * 1e7)), 0.0, mp.FENCE)]
    assert _upload(h, circle, mt=mp.FENCE) == mp.ACCEPTED
    assert _upload(h, [_wp(h, 0, 40, 0, 10)]) == mp.ACCEPTED
    h.set_mode(4, 4, base=129)
    h.run(h.t + 15.0)
    # GF_ACTION 2 (PX4 default): Hold just past the 15 m circle
    assert _mode(h) == HOLD and any("Geofence" in t for _, t in h.texts())
    assert 14.0 < _ned(h)[0] < 22.0
    # the fence downloads back
    h.send(h.cli["gcs"].mav.mission_request_list_encode(1, 1, mp.FENCE), "gcs")
    assert h.of("MISSION_COUNT", "gcs")[-1].msg.count == 1


def test_reposition_frames_as_px4_main_and_flies_there():
    h = Harness()
    _airborne(h)
    lat, lon = h.srv.ap.proj.reproject(30.0, -20.0)
    alt = _home(h)[2] + 15.0
    # MAVSDK 4.1 goto_location: COMMAND_INT in MAV_FRAME_GLOBAL (0) -> UNSUPPORTED_MAV_FRAME
    h.send(h.mav.command_int_encode(1, 1, 0, 192, 0, 0, -1.0, 1.0, 0.0, NAN,
                                    int(lat * 1e7), int(lon * 1e7), alt))
    assert h.acks()[-1][:2] == (192, 19)
    h.run(h.t + 2.0)
    assert math.dist(_ned(h), (0, 0, -10)) < 0.5         # did not move
    # without "change mode" (param2 bit 0): UNSUPPORTED, as PX4's commander
    h.send(h.mav.command_int_encode(1, 1, 5, 192, 0, 0, -1.0, 0.0, 0.0, NAN,
                                    int(lat * 1e7), int(lon * 1e7), alt))
    assert h.acks()[-1][:2] == (192, 3)
    # MAV_FRAME_GLOBAL_INT (5): ACCEPTED, Hold, flies there at MPC_XY_CRUISE and holds
    h.send(h.mav.command_int_encode(1, 1, 5, 192, 0, 0, -1.0, 1.0, 0.0, NAN,
                                    int(lat * 1e7), int(lon * 1e7), alt))
    assert h.acks()[-1][:2] == (192, 0)
    h.run(h.t + 14.0)
    assert math.dist(_ned(h), (30, -20, -15)) < 0.5 and _mode(h) == HOLD
    # DO_CHANGE_SPEED 2 m/s then a reposition 20 m north: about 10 s, not 4
    h.cmd(178, 1.0, 2.0, -1.0)
    assert h.acks()[-1][:2] == (178, 0)
    lat2, lon2 = h.srv.ap.proj.reproject(50.0, -20.0)
    h.cmd(192, -1.0, 1.0, 0.0, NAN, lat2, lon2, alt)      # COMMAND_LONG: degrees
    assert h.acks()[-1][:2] == (192, 0)
    h.run(h.t + 5.0)
    assert 36.0 < _ned(h)[0] < 44.0
    h.run(h.t + 8.0)
    assert abs(_ned(h)[0] - 50.0) < 0.5


def test_set_home_moves_rtl_and_home_position():
    h = Harness()
    _airborne(h)
    lat, lon = h.srv.ap.proj.reproject(15.0, 10.0)
    h.send(h.mav.command_int_encode(1, 1, 5, 179, 0, 0, 0.0, NAN, NAN, NAN,
                                    int(round(lat * 1e7)), int(round(lon * 1e7)), _home(h)[2]))
    assert h.acks()[-1][:2] == (179, 0)
    h.cmd(410)
    hp = h.of("HOME_POSITION")[-1].msg
    assert (hp.latitude, hp.longitude) == (int(round(lat * 1e7)), int(round(lon * 1e7)))
    assert (hp.x, hp.y) == (pytest.approx(15.0, abs=0.01), pytest.approx(10.0, abs=0.01))
    h.cmd(20)
    h.run(h.t + 40.0)
    n, e, d = _ned(h)
    assert math.hypot(n - 15.0, e - 10.0) < 1.0 and abs(d) < 0.3 and not h.srv.ap.armed


def test_orbit_circles_the_centre_and_loiter_unlim_holds():
    h = Harness()
    _airborne(h)
    lat, lon = h.srv.ap.proj.reproject(10.0, 0.0)
    h.cmd(34, 5.0, 2.0, 0.0, NAN, lat, lon, _home(h)[2] + 10.0)
    assert h.acks()[-1][:2] == (34, 0)
    h.run(h.t + 8.0)
    rs, angs = [], []

    def watch(h):
        n, e, _ = _ned(h)
        rs.append(math.hypot(n - 10.0, e))
        angs.append(math.atan2(e, n - 10.0))
    h.run(h.t + 10.0, each=watch)
    assert _mode(h) == ORBIT
    assert max(abs(r - 5.0) for r in rs) < 0.6
    turned = sum(math.remainder(b - a, 2 * math.pi) for a, b in zip(angs, angs[1:]))
    assert turned == pytest.approx(2.0 / 5.0 * 10.0, rel=0.15)    # clockwise (east of north +)
    h.cmd(17)
    assert h.acks()[-1][:2] == (17, 0)
    h.run(h.t + 1.1)
    assert _mode(h) == HOLD
    # on the ground orbit is refused
    g = Harness()
    g.run(4.5)
    g.cmd(34, 5.0, 2.0, 0.0, NAN, NAN, NAN, NAN)
    assert g.acks()[-1][:2] == (34, 1)


def test_reboot_restarts_boot_time_and_keeps_parameters():
    h = Harness()
    h.run(6.0)
    h.send(h.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 7.5, 9))
    h.arm()
    h.cmd(246, 1.0)
    assert h.acks()[-1][:2] == (246, 2)                  # DENIED armed
    h.disarm(force=True)
    h.cmd(246, 1.0)
    assert h.acks()[-1][:2] == (246, 0)
    assert h.srv.time_boot_ms < 20 and h.srv.reboots == 1
    h.run(1.0)
    assert h.of("HEARTBEAT")[-1].msg.system_status == 0  # UNINIT again after boot
    assert h.last[("offboard", "ATTITUDE")].time_boot_ms < 1100
    h.send(h.mav.param_request_read_encode(1, 1, b"MPC_XY_CRUISE", -1))
    assert h.of("PARAM_VALUE")[-1].msg.param_value == pytest.approx(7.5)
    h.arm()
    assert h.acks()[-1][:2] == (400, 1)                  # "heading estimate not stable" again
    h.cmd(246, 2.0)
    assert h.acks()[-1][:2] == (246, 3)                  # shutdown: not in this SITL


def _sticks(x=0, y=0, z=500, r=0):
    return lambda h: h.send(h.cli["gcs"].mav.manual_control_encode(1, x, y, z, r, 0), "gcs")


def test_manual_control_posctl_climbs_flies_and_rc_loss_without_it():
    h = Harness()
    h.send(h.cli["gcs"].mav.heartbeat_encode(6, 8, 0, 0, 0, 3), "gcs")
    h.run(4.5)
    h.set_mode(3, 0)
    h.arm()
    assert h.acks()[-1][:2] == (400, 1)                  # no MANUAL_CONTROL yet
    h.run(h.t + 0.3, each=_sticks())
    h.arm()
    assert h.acks()[-1][:2] == (400, 0)
    # full throttle: MPC_Z_VEL_MAX_UP (3 m/s); centred: holds
    h.run(h.t + 3.0, each=_sticks(z=1000))
    assert 5.0 < -_ned(h)[2] < 10.0
    h.run(h.t + 2.0, each=_sticks())
    z0 = _ned(h)[2]
    h.run(h.t + 2.0, each=_sticks())
    assert abs(_ned(h)[2] - z0) < 0.3 and _mode(h) == POSCTL
    # full forward stick, nose north (heading 0): north at up to MPC_VEL_MANUAL (10 m/s)
    n0 = _ned(h)[0]
    h.run(h.t + 4.0, each=_sticks(x=1000))
    v = h.last[("offboard", "LOCAL_POSITION_NED")]
    assert _ned(h)[0] - n0 > 15.0 and 8.0 < v.vx < 10.5 and abs(v.vy) < 0.5
    # within the deadzone (MAN_DEADZONE 0.1): nothing
    assert nv.expo_deadzone(0.09, 0.6, 0.1) == 0.0
    assert nv.expo_deadzone(1.0, 0.6, 0.1) == pytest.approx(1.0)
    assert nv.expo_deadzone(0.55, 0.6, 0.1) == pytest.approx(0.4 * 0.5 + 0.6 * 0.125)
    # MANUAL_CONTROL stops: after COM_RC_LOSS_T (0.5 s) NAV_RCL_ACT (RTL)
    t_last = h.t
    h.run(h.t + 1.6)
    assert _mode(h) == RTL and any("Failsafe activated: manual control lost" in t for _, t in h.texts(since=t_last + 0.5))
    # no RC-loss failsafe while MANUAL_CONTROL arrived
    assert all(ts > t_last for ts, txt in h.texts() if "Failsafe activated: manual control lost" in txt)


def test_manual_control_altctl_tilts_with_the_stick():
    h = Harness()
    h.run(4.5)
    h.set_mode(2, 0)
    h.run(h.t + 0.3, each=_sticks())
    h.arm()
    h.run(h.t + 3.0, each=_sticks(z=900))
    up = -_ned(h)[2]
    assert up > 3.0
    h.run(h.t + 1.5, each=_sticks(y=600))                # roll right: east (nose north)
    att = h.last[("offboard", "ATTITUDE")]
    assert att.roll == pytest.approx(math.radians(35) * nv.expo_deadzone(0.6, 0.6, 0.1), abs=0.05)
    assert h.last[("offboard", "LOCAL_POSITION_NED")].vy > 1.0
    assert abs(-_ned(h)[2] - up) < 1.0                   # the height is held


def _global_sp(h, north, east, up, mask=0x0DF8, frame=6, afx=0.0):
    lat, lon = h.srv.ap.proj.reproject(north, east)
    h.send(h.mav.set_position_target_global_int_encode(h.ms, 1, 1, frame, mask, int(round(lat * 1e7)),
                                                       int(round(lon * 1e7)), up, 0, 0, 0, afx, 0, 0, 0, 0))


def test_global_int_setpoints_fly_and_keep_offboard_alive():
    h = Harness()
    h.run(4.2)
    each = lambda h: _global_sp(h, 0.0, 0.0, 5.0)           # noqa: E731
    h.run(h.t + 0.5, each=each)
    h.arm()
    h.set_mode(6, 0, base=129)
    h.run(h.t + 8.0, each=each)
    assert math.dist(_ned(h), (0, 0, -5)) < 0.3
    h.run(h.t + 12.0, each=lambda h: _global_sp(h, 20.0, -10.0, 8.0))
    assert math.dist(_ned(h), (20, -10, -8)) < 0.3
    # AMSL (frame 5) is the same place
    h.run(h.t + 3.0, each=lambda h: _global_sp(h, 20.0, -10.0, _home(h)[2] + 8.0, frame=5))
    assert math.dist(_ned(h), (20, -10, -8)) < 0.3
    assert _mode(h) == OFFBOARD and h.srv.ap.counters["failsafes"] == 0
    assert h.srv.counters["refused_setpoints"] == 0
    # a frame PX4 does not take is refused and counted
    _global_sp(h, 0, 0, 5.0, frame=1)
    assert h.srv.refused_reasons.get("frame") == 1


def test_acceleration_setpoints_are_taken_as_px4_does():
    h = Harness()
    h.run(4.2)
    hover = lambda h: h.send(h.mav.set_position_target_local_ned_encode(    # noqa: E731
        h.ms, 1, 1, 1, 0x0DF8, 0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0))
    h.run(h.t + 0.5, each=hover)
    h.arm()
    h.set_mode(6, 0, base=129)
    h.run(h.t + 8.0, each=hover)
    # acceleration only (ignore position and velocity: 0b110_0011_1111 = 0x0C3F) north 1 m/s^2,
    # z acceleration 0: it speeds up north and the offboard link stays alive
    acc = lambda h: h.send(h.mav.set_position_target_local_ned_encode(    # noqa: E731
        h.ms, 1, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, 1.0, 0.0, 0.0, 0, 0))
    h.run(h.t + 3.0, each=acc)
    v = h.last[("offboard", "LOCAL_POSITION_NED")]
    assert 2.0 < v.vx < 4.0 and _mode(h) == OFFBOARD
    assert h.srv.ap.counters["failsafes"] == 0 and h.srv.counters["refused_setpoints"] == 0
    # position with acceleration feed-forward (0x0C38) is taken too; FORCE_SET is refused
    h.send(h.mav.set_position_target_local_ned_encode(h.ms, 1, 1, 1, 0x0C38, 0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0))
    h.send(h.mav.set_position_target_local_ned_encode(h.ms, 1, 1, 1, 0x0C3F | 512, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0))
    assert h.srv.refused_reasons == {"force": 1}


def test_mission_current_once_a_second_on_each_link_carries_the_mission():
    # GIVEN a two-item mission uploaded, not flown WHEN 10 s pass THEN each link gets
    # MISSION_CURRENT at PX4's 1 Hz (one source, streams.py), with the mission's length
    h = Harness()
    h.send(h.cli["gcs"].mav.heartbeat_encode(6, 8, 0, 0, 0, 3), "gcs")
    assert _upload(h, [_wp(h, 0, 0, 0, 8, mp.NAV_TAKEOFF), _wp(h, 1, 20, 0, 8)]) == mp.ACCEPTED
    t0 = h.t + 0.5
    h.run(t0 + 10.0)
    for link in ("offboard", "gcs"):
        cur = [r.msg for r in h.of("MISSION_CURRENT", link, since=t0)]
        assert 9 <= len(cur) <= 11, (link, len(cur))
        assert {(m.seq, m.total, m.mission_state) for m in cur} == {(0, 2, nv.MS_NOT_STARTED)}
