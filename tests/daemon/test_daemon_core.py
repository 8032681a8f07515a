"""The daemon core against the scripted fake PX4 (sans-I/O, simulation time)."""

import math

import numpy as np
import pytest

from offboard.config import load_config
from offboard.daemon import PHASE_CODES, DaemonCore, ExitCode, Phase
from offboard.records import col, telemetry_metrics, trace_array

from .fake_px4 import HOLD, LAND, FakePx4, exchange, run

SHORT = ["daemon.track_vehicle_s=4", "daemon.takeoff_vehicle_s=3", "daemon.metrics_start_s=1"]


def make(extra=(), **fake_kw):
    cfg = load_config(None, SHORT + list(extra))
    core = DaemonCore(cfg)
    return core, FakePx4(**fake_kw)


def phases(core):
    return [t for _, lvl, t in core.log if lvl == "phase"]


@pytest.fixture(scope="module")
def flown():
    core, fake = make(arm_refused_s=0.0)
    run(core, fake, max_s=60)
    return core, fake


def test_full_flight_lands_disarms_exit_0_and_tracks(flown):
    core, fake = flown
    assert core.exit_code == ExitCode.OK, core.reason
    assert phases(core) == ["wait_heartbeat", "wait_telemetry", "prime", "request_offboard",
                            "arm", "takeoff", "track", "descend", "land"]
    # PX4 order: stream before OFFBOARD, OFFBOARD before arming, and never arm before streaming
    cmds = [c for _, c, *_ in fake.commands]
    assert cmds.index(176) < cmds.index(400) < cmds.index(21)
    t_offboard = next(t for t, c, *_ in fake.commands if c == 176)
    first_sp_tb = fake.setpoints[0][0]
    assert t_offboard * 1000 - first_sp_tb >= 1000 - 1e-6
    # every setpoint carries the time_boot_ms of a sample and there is one per sample
    tbs = [s[0] for s in fake.setpoints]
    assert tbs == sorted(set(tbs)) and all(tb % 10 == 0 for tb in tbs)
    m = telemetry_metrics(core, trace_array(core))
    assert m["pos_rms_3d_m"] < 0.005
    assert "torque_tv_nm_s" in m["unavailable"]
    assert not fake.armed


def test_arming_refused_after_boot_is_retried_and_reported():
    core, fake = make(arm_refused_s=4.0)
    run(core, fake, max_s=60)
    assert core.exit_code == ExitCode.OK
    warn = [t for _, lvl, t in core.log if lvl == "warning" and "arming refused" in t]
    assert warn and "TEMPORARILY_REJECTED" in warn[0] and "heading estimate not stable" in warn[0]
    assert core.arm_attempts >= 2


def test_a_refused_arming_is_retried_after_arm_retry_s_of_vehicle_time():
    # a vehicle whose clock runs 8 times as fast as the daemon's (a simulator sped up, or in
    # lockstep): the retries follow the vehicle's clock, which its refusal (the estimator
    # settling) is counted in, not the daemon's (8 s of the vehicle's flight per retry)
    core, fake = make(arm_refused_s=4.0)
    run(core, fake, max_s=60, wall_per_step=fake.dt / 8)
    assert core.exit_code == ExitCode.OK, core.reason
    arms = [t for t, c, *_ in fake.commands if c == 400]
    assert len(arms) >= 3
    gaps = np.diff(arms[:3])
    assert np.all(np.abs(gaps - core.d.arm_retry_s) <= 0.02), gaps
    assert arms[2] <= 4.0 + core.d.arm_retry_s + 0.02


def test_arming_refused_until_deadline_exits_refused_with_reason():
    core, fake = make(["daemon.arm_timeout_s=3"], arm_refused_s=1e9)
    run(core, fake, max_s=30)
    assert core.exit_code == ExitCode.REFUSED
    assert "TEMPORARILY_REJECTED" in core.reason and "heading estimate" in core.reason
    assert not fake.armed


def test_offboard_refused_reports_ack_result_and_never_arms():
    core, fake = make(refuse_offboard=True)
    run(core, fake, max_s=30)
    assert core.exit_code == ExitCode.REFUSED
    assert "OFFBOARD refused after 3 attempts" in core.reason and "TEMPORARILY_REJECTED" in core.reason
    assert 400 not in [c for _, c, *_ in fake.commands]
    assert [c for _, c, *_ in fake.commands].count(176) == 3


def _in_track(after_s):
    state = {}

    def hook(now, core, fake):
        if core.phase is Phase.TRACK and "t" not in state:
            state["t"] = now
        if "t" in state and now - state["t"] >= after_s and "done" not in state:
            state["done"] = now
            return True
        return False
    return hook


def test_mode_taken_away_stops_commanding_at_once():
    core, fake = make()
    seen = {}
    heartbeat = fake.heartbeat

    def hb_after_switch():          # the time_boot_ms of each heartbeat sent after the switch
        if "t" in seen:
            seen.setdefault("hb_tb", []).append(fake.tb())
        return heartbeat()
    fake.heartbeat = hb_after_switch

    def hook(now, core, fake):
        if core.phase is Phase.TRACK and "t" not in seen:
            seen["t"] = now
            fake.mode = (3, 0)                      # an operator switches to POSCTL
            seen["n"] = len(fake.setpoints)
            seen["cmds"] = len(fake.commands)
    run(core, fake, max_s=60, on_step=hook)
    assert core.exit_code == ExitCode.MODE_TAKEN
    assert "POSCTL" in core.reason
    # the first heartbeat that shows POSCTL is where the daemon learns of it: it sends no
    # setpoint for that sample or any later one (the heartbeat comes before the sample), so
    # only the samples between the switch and that heartbeat (under 1 s at 100 Hz) had one
    hb_tb = seen["hb_tb"][0]
    after = fake.setpoints[seen["n"]:]
    assert all(tb < hb_tb for tb, *_ in after), (hb_tb, [tb for tb, *_ in after if tb >= hb_tb][:5])
    assert len(after) < 100
    # no fight: after the switch, no command at all (no OFFBOARD re-request, no landing)
    assert fake.commands[seen["cmds"]:] == []
    # none after the exit either
    n_done = len(fake.setpoints)
    for _ in range(50):
        exchange(core, fake, fake.step(), fake.t)
    assert len(fake.setpoints) == n_done
    assert 21 not in [c for _, c, *_ in fake.commands]      # does not fight: no command


def test_heartbeat_loss_stops_streaming_and_exits():
    core, fake = make()
    seen = {}

    def hook(now, core, fake):
        if core.phase is Phase.TRACK and "t" not in seen:
            seen["t"] = now
            fake.silent = True
    end = run(core, fake, max_s=60, on_step=hook)
    assert core.exit_code == ExitCode.LINK_LOST
    # missing from when it was due (1 s after the last) for link_lost_s = 3 s
    assert end - core.session.last_heartbeat_at == pytest.approx(1.0 + 3.0, abs=0.011)
    assert end - seen["t"] <= 1.0 + 1.0 + 3.0 + 0.011   # up to a period since the last one + due + 3 s
    assert "heartbeat lost" in core.reason


def test_signal_in_flight_lands_stops_streaming_waits_for_disarm():
    core, fake = make()
    seen = {}

    def hook(now, core, fake):
        if core.phase is Phase.TRACK and "t" not in seen:
            seen["t"] = now
            for b in core.request_stop(now, "SIGINT"):
                exchange(core, fake, fake.receive(b), now)
            seen["n"] = len(fake.setpoints)
    run(core, fake, max_s=60, on_step=hook)
    assert core.exit_code == ExitCode.SIGNAL
    assert "landed and disarmed" in core.reason
    assert len(fake.setpoints) == seen["n"]          # streaming stopped at once
    assert fake.mode == LAND and not fake.armed


def test_signal_before_flight_exits_at_once():
    core, fake = make()
    run(core, fake, max_s=0.5)
    core.request_stop(0.5, "SIGTERM")
    assert core.done and core.exit_code == ExitCode.SIGNAL


def test_max_altitude_breach_takes_configured_action():
    core, fake = make(["safety.max_altitude_m=3.0", "safety.breach_action=land"])
    run(core, fake, max_s=60)
    assert core.exit_code == ExitCode.BREACH and "max_altitude_m" in core.reason
    assert fake.mode == LAND and not fake.armed


def test_geofence_breach_hold():
    core, fake = make(["safety.geofence_radius_m=1.0", "safety.breach_action=hold"])
    run(core, fake, max_s=60)
    assert core.exit_code == ExitCode.BREACH and "geofence_radius_m" in core.reason
    assert fake.mode == HOLD


def test_not_a_px4_refused():
    core, fake = make(autopilot=3)    # ArduPilot
    run(core, fake, max_s=5)
    assert core.exit_code == ExitCode.FAILED and "not a PX4" in core.reason


def test_no_heartbeat_times_out_with_message():
    core, fake = make(["daemon.heartbeat_timeout_s=2"])
    fake.silent = True
    fake.step = lambda: []
    run(core, fake, max_s=5, wall_per_step=0.01)
    assert core.exit_code == ExitCode.FAILED and "no heartbeat" in core.reason


def test_no_heartbeat_with_signing_required_names_the_unsigned_heartbeats_dropped():
    """An autopilot that does not sign, against a daemon holding a key: its heartbeats are
    dropped; the failure says so, and from which system, instead of only 'no heartbeat'."""
    from offboard.transport.codec import signing_key_from_passphrase
    core, fake = make(["daemon.heartbeat_timeout_s=2.5"])
    core.codec.setup_signing(signing_key_from_passphrase("k"), now_us=1_765_000_000_000_000,
                             require_signing=True)
    run(core, fake, max_s=5)
    n = core.codec.counters.unsigned_heartbeats[1]
    assert n >= 2 and set(core.codec.counters.unsigned_heartbeats) == {1}
    assert core.exit_code == ExitCode.FAILED and core.reason.startswith("no heartbeat")
    assert (f"{n} unsigned heartbeats from system 1 were dropped because signing is required"
            in core.reason), core.reason
    assert core.stats()["unsigned_heartbeats_by_system"] == {"1": n}


def test_stale_and_nonfinite_samples_are_not_stepped_on():
    core, fake = make()
    run(core, fake, max_s=1.5)
    assert core.streaming
    n = len(fake.setpoints)
    tb = fake.tb()
    mav = fake.mav
    dup = fake._pack(mav.local_position_ned_encode(tb, 0, 0, 0, 0, 0, 0))           # not newer
    nan = fake._pack(mav.local_position_ned_encode(tb + 5, math.nan, 0, 0, 0, 0, 0))  # non-finite
    old_att = fake._pack(mav.local_position_ned_encode(tb + 500, 0, 0, 0, 0, 0, 0))   # attitude stale
    for d in (dup, nan, old_att):
        exchange(core, fake, [d], 1.5)
    assert len(fake.setpoints) == n
    assert (core.samples_stale, core.samples_nonfinite, core.samples_no_attitude) == (1, 1, 1)


def test_dt_from_vehicle_timestamps_clamped(flown):
    core, fake = flown
    tr = trace_array(core)
    dts = col(tr, "dt_s")
    assert np.all(dts >= core.d.dt_min_s) and np.all(dts <= core.d.dt_max_s)
    np.testing.assert_allclose(dts[1:], 0.01, atol=1e-12)


def test_adaptation_frozen_and_reset_on_ground(flown):
    core, fake = flown
    tr = trace_array(core)
    ph = col(tr, "phase")
    adapt = col(tr, "adapt")
    h = col(tr, "pos_u_m")
    w = col(tr, "w_norm")
    ground = (h <= core.d.ground_height_m) & np.isin(ph, [PHASE_CODES[Phase.TAKEOFF]])
    assert ground.any() and not adapt[ground].any() and np.all(w[ground] == 0.0)
    assert adapt[ph == PHASE_CODES[Phase.TRACK]].all()
    assert w[ph == PHASE_CODES[Phase.TRACK]].max() > 0.0


def _record(core, fake, max_s):
    inputs = []
    orig = core.on_datagram

    def rec(data, now):
        inputs.append(("d", data, now))
        return orig(data, now)
    core.on_datagram = rec
    orig_t = core.on_timer

    def rec_t(now):
        inputs.append(("t", None, now))
        return orig_t(now)
    core.on_timer = rec_t
    run(core, fake, max_s=max_s)
    return inputs


def test_replay_of_recorded_inputs_reproduces_setpoints_bit_for_bit():
    core, fake = make()
    inputs = _record(core, fake, 60)
    assert core.exit_code == ExitCode.OK
    sent1 = [tuple(s) for s in fake.setpoints]
    # feed the same (datagram, time) sequence into a fresh core; collect its setpoints
    core2 = DaemonCore(core.cfg)
    out = list(core2.start(0.0))
    for kind, data, now in inputs:
        out += core2.on_datagram(data, now) if kind == "d" else core2.on_timer(now)
    from pymavlink.dialects.v20 import common as m2
    rx = m2.MAVLink(None)
    sent2 = []
    for b in out:
        for msg in rx.parse_buffer(b) or []:
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                sent2.append((msg.time_boot_ms, tuple(msg.q), msg.thrust, msg.type_mask))
    assert sent2 == sent1 and len(sent1) > 1000
    assert core2.exit_code == ExitCode.OK


def test_px4_sih_config_differs_only_in_vehicle_facts_and_flies_the_fake():
    import dataclasses
    from offboard.config import default_config_path
    from offboard.schema import to_dict
    from offboard.thrust import newton_to_norm
    sih = load_config(default_config_path("px4-sih.yaml"))
    flight = load_config()
    a, b = to_dict(sih), to_dict(flight)
    # the SITL's sections fly SIH's vehicle with PX4's own inner loop at SIH's 250 Hz
    # (attitude_controller.law px4) and report EKF2's errors (sitl.noise only); the daemon's
    # differ from flight.yaml's only by what fits it to that slower inner loop (issue 14,
    # item 4: tests/sitl/test_px4_daemon_bars.py)
    assert sorted(k for k in a if a[k] != b[k]) == ["attitude_controller", "daemon", "plant",
                                                    "position_controller", "sitl", "vehicle"]
    assert [k for k in a["sitl"] if a["sitl"][k] != b["sitl"][k]] == ["noise"]
    assert sorted(k for k in a["daemon"] if a["daemon"][k] != b["daemon"][k]) == \
        ["estimator_model", "inner_loop_delay_s", "position_observer_rad_s",
         "predictor_bias_rad_s"]
    pa, pb = a["position_controller"], b["position_controller"]
    assert sorted(k for k in pa if pa[k] != pb[k]) == ["alpha", "beta", "c1", "eps",
                                                       "feedforward", "rbf", "thrust_max_n"]
    assert [k for k in pa["rbf"] if pa["rbf"][k] != pb["rbf"][k]] == ["gamma"]
    ac = sih.attitude_controller
    assert ac.law == "px4" and ac.rate_hz == 250.0
    assert dataclasses.replace(ac, law="tsmc", rate_hz=flight.attitude_controller.rate_hz) \
        == flight.attitude_controller
    assert newton_to_norm(sih.vehicle.weight_n, sih.vehicle) == pytest.approx(0.49, abs=0.001)
    # the fake's attitude loop is perfect (no lag): the predictor's PX4 attitude lag and the
    # attitude low-pass, fitted to PX4's 0.2 s (measured there: 0.059 m with them), are off
    cfg = load_config(default_config_path("px4-sih.yaml"),
                      SHORT + ["daemon.inner_loop_delay_s=0", "daemon.attitude_filter_hz=0"])
    core = DaemonCore(cfg)
    fake = FakePx4(mass_kg=1.0, hover_norm=0.4905, arm_refused_s=0.0)
    run(core, fake, max_s=40)
    assert core.exit_code == ExitCode.OK, core.reason
    # (0.018 m: px4-sih.yaml's softer surface, beta 0.9 and eps 0.076 since the 2026-12-25
    # retune, and its slower network, gamma 24, hold the fake's residual longer than
    # flight.yaml's 0.75 / 0.05 / 50, 0.003 m; 0.010 m before the retune)
    assert telemetry_metrics(core, trace_array(core))["pos_rms_3d_m"] < 0.025


def test_heartbeat_loss_with_reconnect_waits_for_the_link_and_the_disarm():
    core, fake = make(["daemon.reconnect_timeout_s=10"])
    seen = {}

    def hook(now, core, fake):
        if core.phase is Phase.TRACK and "t" not in seen:
            seen["t"] = now
            fake.silent = True
            seen["n"] = None
        if "t" in seen and core.phase is Phase.FAILSAFE and seen["n"] is None:
            seen["n"] = len(fake.setpoints)              # streaming stopped here
            fake.silent = False
    run(core, fake, max_s=60, on_step=hook)
    assert core.exit_code == ExitCode.LINK_LOST
    assert "link regained" in core.reason and "disarmed" in core.reason
    assert len(fake.setpoints) == seen["n"]
    assert not fake.armed                               # the vehicle's own failsafe landed it


@pytest.fixture(scope="module")
def slow_uplink():
    """The same flight through an 80 ms uplink, with and without delay compensation (the
    fake's attitude is perfect, so it takes more delay than the SITL to make the loop ring)."""
    out = {}
    for on in (True, False):
        core, fake = make([f"daemon.delay_compensation={str(on).lower()}"], arm_refused_s=0.0,
                          uplink_delay_steps=8)
        run(core, fake, max_s=60)
        out[on] = core
    return out


def test_timesync_measures_the_loop_delay_in_vehicle_time(slow_uplink):
    core = slow_uplink[True]
    assert core.exit_code == ExitCode.OK, core.reason
    st = core.stats()
    assert st["loop_delay_ms"] == pytest.approx(80.0)
    ts = st["timesync"]
    assert ts["sent"] >= 5 * 10 and ts["replies"] == ts["sent"] and ts["rejected"] == 0
    assert slow_uplink[False].stats()["timesync"]["sent"] == 0       # off: not even asked


def test_delay_compensation_restores_tracking_through_a_slow_uplink(slow_uplink):
    rms = {on: telemetry_metrics(core, trace_array(core))["pos_rms_3d_m"]
           for on, core in slow_uplink.items()}
    assert slow_uplink[False].exit_code == ExitCode.OK
    assert rms[True] < 0.1 * rms[False], rms
    assert rms[True] < 0.002, rms


def test_timesync_replies_that_are_not_ours_are_rejected():
    core, fake = make()
    from pymavlink.dialects.v20 import common as mavlink2
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    core.start(0.0)
    core.on_datagram(bytes(mav.heartbeat_encode(2, 12, 1, 0, 3).pack(mav)), 0.0)
    core.control._ts_pending.append(5_000_000)
    for tc1, ts1 in ((9_000_000, 4_000_000),        # not a request we sent
                     (5_000_000 + int(0.5e9), 5_000_000)):   # 500 ms > delay_max_s
        core.on_datagram(bytes(mav.timesync_encode(tc1, ts1).pack(mav)), 0.1)
    assert core.control.timesync_rejected == 2 and core.control.delay_ms == 0.0
    core.control._ts_pending.append(6_000_000)
    core.on_datagram(bytes(mav.timesync_encode(6_000_000 + 12_000_000, 6_000_000).pack(mav)), 0.2)
    assert core.control.timesync_replies == 1 and core.control.delay_ms == pytest.approx(12.0)


def test_heading_held_on_the_ground_then_turned_in_the_air(flown):
    """The trajectory's yaw (0, east) differs from the vehicle's heading (north, pi/2 in ENU):
    on the ground the commanded yaw is the heading itself (friction holds a landed vehicle's
    yaw), in the air it turns to the reference."""
    core, _ = flown
    tr = trace_array(core)
    ph, adapt, yaw, cmd_yaw = (col(tr, k) for k in ("phase", "adapt", "yaw_rad", "cmd_yaw_rad"))
    takeoff = ph == PHASE_CODES[Phase.TAKEOFF]
    ground, air = takeoff & (adapt == 0), takeoff & (adapt == 1)
    assert ground.sum() > 10 and air.sum() > 10
    assert np.array_equal(cmd_yaw[ground], yaw[ground])
    assert np.allclose(yaw[ground], math.pi / 2, atol=1e-6)
    assert abs(math.remainder(cmd_yaw[air][-1], 2 * math.pi)) < 0.02
