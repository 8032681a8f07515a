"""PX4's full parameter set (plant_sitl/params.py): the 887 parameters of genuine PX4 main's
SIH airframe served, the vehicle's derived from the config, the behaviour's wired to it,
PARAM_SET stored and echoed, unknown names unanswered, PARAM_REQUEST_LIST paced as PX4's
MavlinkParametersManager; AUTOPILOT_VERSION in PX4's version encoding with truthful
capabilities (plant_sitl/identity.py)."""
from __future__ import annotations

import collections
import csv
import struct

import pytest

from plant_sitl import identity
from plant_sitl.params import BURST, BURST_PERIOD_US, NAVIGATION_WIRED, PX4_CSV

from .harness import NAN, Harness, sitl_config

SHARED_CSV_SHA256 = "8d8a656e607b4391c6050e4529d24ffdfc6b747e590f6ae9eebd63bca752a418"


def _csv():
    with open(PX4_CSV, newline="") as f:
        return {r["name"]: (int(r["mav_param_type"]), r["value"]) for r in csv.DictReader(f)
                if r["name"] != "_HASH_CHECK"}


def _value(pv):
    if pv.param_type == 6:
        return struct.unpack("<i", struct.pack("<f", pv.param_value))[0]
    return pv.param_value


def _f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _list(h):
    n = len(h.of("PARAM_VALUE"))
    h.send(h.mav.param_request_list_encode(1, 1))
    h.run(h.t + 0.3)
    return h.of("PARAM_VALUE")[n:]


def test_the_bundled_csv_is_the_shared_recording():
    import hashlib
    assert hashlib.sha256(PX4_CSV.read_bytes()).hexdigest() == SHARED_CSV_SHA256
    assert len(_csv()) == 887


def test_request_list_serves_every_px4_parameter_by_name_order():
    h = Harness(keep={"PARAM_VALUE"})
    h.run(0.2)
    lst = _list(h)
    hash_, params = lst[0].msg, [r.msg for r in lst[1:]]
    count = hash_.param_count
    assert (hash_.param_id, hash_.param_type, hash_.param_index) == ("_HASH_CHECK", 5, 65535)
    assert len(params) == count == 887 + 15            # + ATC_* (14) and LNDMC_TRIG_TIME
    names = [m.param_id for m in params]
    assert names == sorted(names) and [m.param_index for m in params] == list(range(count))
    got = {m.param_id: m for m in params}
    kind = h.srv.params.kind
    for name, (ptype, text) in _csv().items():
        m = got[name]
        assert m.param_type == ptype, name
        if kind[name] == "served" or name in NAVIGATION_WIRED:   # the CSV's default, bit for bit
            want = int(text) if ptype == 6 else _f32(float(text))
            assert _value(m) == want, name
    for name in ("SYS_AUTOSTART", "COM_RC_IN_MODE", "COM_ARM_WO_GPS", "MC_ROLL_P"):
        assert kind[name] == "served" and name in got
    # the navigator's parameters: PX4's, at the CSV's value, and wired (the SITL reads them)
    for name in ("MPC_XY_VEL_MAX", "NAV_RCL_ACT", "NAV_ACC_RAD", "GF_ACTION", "COM_RC_LOSS_T"):
        assert kind[name] == "wired" and name in NAVIGATION_WIRED and name in got
    assert _value(got["COM_RC_IN_MODE"]) == 1 and _value(got["NAV_RCL_ACT"]) == 2
    assert _value(got["SYS_AUTOSTART"]) == 10040 and _value(got["MC_ROLL_P"]) == pytest.approx(4.0)


def test_vehicle_parameters_derive_from_the_config_and_behaviour_ones_are_wired():
    cfg = sitl_config("plant.mass_scale=1.25", "plant.inertia_kg_m2=[0.02, 0.03, 0.05]",
                      "plant.arm_length_m=0.25", "sitl.sysid=4", "sitl.px4.COM_OF_LOSS_T=2.0",
                      "sitl.home.lat_deg=10.5")
    h = Harness(cfg, keep={"PARAM_VALUE"})
    h.run(0.2)
    for name in ("SIH_MASS", "SIH_IXX", "SIH_IYY", "SIH_IZZ", "SIH_L_ROLL", "MAV_SYS_ID",
                 "COM_OF_LOSS_T", "SIH_LOC_LAT0", "SIH_T_MAX"):
        h.send(h.mav.param_request_read_encode(4, 1, name.encode(), -1))
    pv = {r.msg.param_id: r.msg for r in h.of("PARAM_VALUE")}
    assert pv["SIH_MASS"].param_value == pytest.approx(cfg.plant.mass_kg * 1.25)   # the truth
    assert (pv["SIH_IXX"].param_value, pv["SIH_IYY"].param_value, pv["SIH_IZZ"].param_value) == \
        pytest.approx((0.02, 0.03, 0.05))
    assert pv["SIH_L_ROLL"].param_value == pytest.approx(0.25)
    assert _value(pv["MAV_SYS_ID"]) == 4 and pv["MAV_SYS_ID"].param_type == 6
    assert pv["SIH_LOC_LAT0"].param_value == pytest.approx(10.5)
    assert pv["SIH_T_MAX"].param_value == pytest.approx(cfg.plant.rotor_thrust_max_n)
    assert pv["COM_OF_LOSS_T"].param_value == pytest.approx(2.0) and h.srv.ap.p["COM_OF_LOSS_T"] == 2.0


def test_param_set_on_a_served_parameter_is_stored_and_echoed_unknown_gets_nothing():
    h = Harness(keep={"PARAM_VALUE"})
    h.run(0.2)
    h.send(h.mav.param_set_encode(1, 1, b"MPC_JERK_AUTO", 7.25, 9))
    echo = h.of("PARAM_VALUE")[-1].msg
    assert (echo.param_id, echo.param_value, echo.param_type) == ("MPC_JERK_AUTO", 7.25, 9)
    nav = struct.unpack("<f", struct.pack("<i", 2))[0]            # INT32 byte-wise
    h.send(h.mav.param_set_encode(1, 1, b"COM_ARM_WO_GPS", nav, 6))
    assert _value(h.of("PARAM_VALUE")[-1].msg) == 2
    h.send(h.mav.param_request_read_encode(1, 1, b"MPC_JERK_AUTO", -1))
    assert h.of("PARAM_VALUE")[-1].msg.param_value == 7.25          # kept
    n = len(h.of("PARAM_VALUE"))
    h.send(h.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
    h.send(h.mav.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1))
    h.run(h.t + 0.05)
    assert len(h.of("PARAM_VALUE")) == n and h.srv.counters["param_unknown"] == 2


def test_the_navigators_px4_parameters_are_wired_bounded_and_read_at_once():
    from plant_sitl import mission as mp
    from plant_sitl import navigator as nv
    h = Harness(keep={"PARAM_VALUE"})
    h.run(0.2)
    item = mp.Item(0, 3, 16, 0, 1, 0.0, NAN, 0.0, NAN, 0, 0, 10.0, 0)   # param2 NaN: NAV_ACC_RAD
    assert nv.acceptance_radius(item, h.srv.ap.p) == pytest.approx(2.0)   # PX4's default
    h.send(h.mav.param_set_encode(1, 1, b"NAV_ACC_RAD", 5.5, 9))
    assert h.of("PARAM_VALUE")[-1].msg.param_value == 5.5
    assert nv.acceptance_radius(item, h.srv.ap.p) == 5.5                 # read at once
    bad = struct.unpack("<f", struct.pack("<i", 9))[0]                   # GF_ACTION 9: no such
    h.send(h.mav.param_set_encode(1, 1, b"GF_ACTION", bad, 6))
    assert _value(h.of("PARAM_VALUE")[-1].msg) == 2 and h.srv.ap.p["GF_ACTION"] == 2   # refused
    h.send(h.mav.param_set_encode(1, 1, b"NAV_ACC_RAD", -1.0, 9))
    assert h.srv.ap.p["NAV_ACC_RAD"] == 5.5


def test_request_list_is_paced_as_px4_hash_first_restart_and_stop():
    h = Harness(keep={"PARAM_VALUE"})
    h.run(0.2)
    n = len(h.of("PARAM_VALUE"))
    t0 = h.t
    h.send(h.mav.param_request_list_encode(1, 1))
    for _ in range(200):                               # plant step by plant step (1 ms)
        h.srv.run_steps(1)
        h.drain()
    lst = h.of("PARAM_VALUE")[n:]
    assert len(lst) == 903
    per_step = collections.Counter(round((r.t - t0) * 1e3) for r in lst)
    assert max(per_step.values()) <= BURST                     # never more than 20 at once
    times = sorted(per_step)
    assert all(b - a >= 1 for a, b in zip(times, times[1:]))
    span_ms = times[-1] - times[0]
    # 903 messages, 20 per 1.5 ms: 45 intervals of 1.5 ms (on 1 ms steps: 1-2 ms each)
    assert 45 * BURST_PERIOD_US / 1e3 * 0.6 <= span_ms <= 45 * 2.0 + 1, span_ms
    # a second request while sending restarts at index 0 without the hash
    n = len(h.of("PARAM_VALUE"))
    h.send(h.mav.param_request_list_encode(1, 1))
    h.srv.run_steps(3)
    h.drain()
    h.send(h.mav.param_request_list_encode(1, 1))
    h.srv.run_steps(3)
    h.drain()
    ids = [(r.msg.param_id, r.msg.param_index) for r in h.of("PARAM_VALUE")[n:]]
    assert ids[0] == ("_HASH_CHECK", 65535)
    assert ids.count(("_HASH_CHECK", 65535)) == 1 and ids[20][1] >= 19 and (h.srv.params.names[0], 0) in ids[21:]
    # PX4 answers a list request addressed to its own system id only (not to 0)
    h.send(h.mav.param_set_encode(1, 1, b"_HASH_CHECK", 0.0, 5))
    n = len(h.of("PARAM_VALUE"))
    h.send(h.mav.param_request_list_encode(0, 0))
    h.run(h.t + 0.1)
    assert len(h.of("PARAM_VALUE")) == n
    h.send(h.mav.param_request_list_encode(1, 1))
    # PARAM_SET _HASH_CHECK: the ground station has the list cached, stop sending
    h.send(h.mav.param_set_encode(1, 1, b"_HASH_CHECK", 0.0, 5))
    n = len(h.of("PARAM_VALUE"))
    h.run(h.t + 0.1)
    assert len(h.of("PARAM_VALUE")) == n
    # _HASH_CHECK read by name: the hash
    h.send(h.mav.param_request_read_encode(1, 1, b"_HASH_CHECK", -1))
    m = h.of("PARAM_VALUE")[-1].msg
    assert (m.param_id, m.param_type) == ("_HASH_CHECK", 5)
    assert struct.unpack("<I", struct.pack("<f", m.param_value))[0] == h.srv.params.hash_check()


@pytest.mark.parametrize("tag,number", [
    ("v1.14.0", 0x010E00FF), ("v1.14.0-rc1", 0x010E00C0), ("v1.15.0-beta2", 0x010F0080),
    ("v1.13.0-alpha1", 0x010D0040), ("v1.14.0-12-gabc1234", 0x010E0000),
    ("v1.17.0-beta1-310-g02e73e3b6f48", 0x01110080), ("master", 0)])
def test_px4_version_encoding(tag, number):
    assert identity.px4_version_number(tag) == number


def test_autopilot_version_reports_the_mirrored_release_and_truthful_capabilities():
    h = Harness(keep={"AUTOPILOT_VERSION"})
    h.run(0.2)
    h.cmd(512, 148.0)
    av = h.of("AUTOPILOT_VERSION")[-1].msg
    assert av.flight_sw_version == 0x01110080                  # 1.17.0 beta
    caps = av.capabilities
    for name in ("PARAM_FLOAT", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE",
                 "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "FLIGHT_TERMINATION",
                 "MAVLINK2", "MISSION_FENCE"):
        assert caps & identity.CAPABILITY_BITS[name], name
    assert caps == 0x68DE       # PX4 main's 0xE8FF less MISSION_FLOAT, FTP and MISSION_RALLY
    for name in ("MISSION_RALLY", "FTP", "MISSION_FLOAT", "RESERVED2"):
        assert not caps & identity.CAPABILITY_BITS[name], name    # not implemented: not claimed
    assert caps == identity.capabilities(identity.IMPLEMENTED)
