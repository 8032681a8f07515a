"""sitl.noise's estimator drifts (plant_sitl/noise.py GaussMarkov, TelemetryModel): EKF2's slow
position drift with the velocity error tied to it, as configs/px4-sih.yaml sets them from the
genuine recording (docs/px4-sih-model.md, "Telemetry")."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from offboard.config import ConfigError, default_config_path, load_config
from plant_sitl.noise import GaussMarkov, TelemetryModel

DT = 0.001


def test_drift_keys_are_validated_at_load_naming_the_key_and_bound():
    base = default_config_path("px4-sih.yaml")
    with pytest.raises(ConfigError, match=r"sitl\.noise\.pos_drift_tau_s.*> 0"):
        load_config(base, ["sitl.noise.pos_drift_tau_s=[0.0, 1.0, 1.0]"])
    with pytest.raises(ConfigError, match=r"sitl\.noise\.pos_drift_std_m.*>= 0"):
        load_config(base, ["sitl.noise.pos_drift_std_m=[-0.1, 0.1, 0.1]"])
    with pytest.raises(ConfigError, match=r"sitl\.noise\.vel_drift_pos_gain_per_s.*<= 10"):
        load_config(base, ["sitl.noise.vel_drift_pos_gain_per_s=[11.0, 1.0, 1.0]"])
    with pytest.raises(ConfigError, match=r"sitl\.noise\.pos_drift_smooth_s.*<= 600"):
        load_config(base, ["sitl.noise.pos_drift_smooth_s=[1.0, 1000.0, 1.0]"])


@pytest.mark.parametrize("smooth", [None, (1.0, 1.0, 0.05)])
def test_gauss_markov_has_the_configured_std_and_correlation_time(smooth):
    # GIVEN the fitted horizontal drift (std 0.178 m, tau 3.85 s, smoothing 1 s or none)
    std, tau = (0.178, 0.178, 0.099), (3.85, 3.85, 6.15)
    gm = GaussMarkov(std, tau, 0.004, seed=7, smooth_s=smooth)
    # WHEN sampled every 4 ms (250 Hz) for 2000 s
    x = np.array([gm.at(k) for k in range(0, 500_000)])[2500:]
    # THEN its std is the configured one (within the sampling spread of a slow process)
    assert np.allclose(x.std(axis=0), std, rtol=0.15), x.std(axis=0)
    # AND the smoothed one is smoother: its 0.5 s derivative is smaller than a first-order one's
    d = (x[125:, 0] - x[:-125, 0]) / 0.5
    first_order = std[0] * math.sqrt(2 * (1 - math.exp(-0.5 / tau[0]))) / 0.5
    if smooth is None:
        assert d.std() == pytest.approx(first_order, rel=0.15)
    else:
        assert d.std() < 0.75 * first_order


def test_gauss_markov_depends_only_on_the_seed_and_the_steps_asked_for():
    a = GaussMarkov((0.1,), (2.0,), DT, seed=3, smooth_s=(0.5,))
    b = GaussMarkov((0.1,), (2.0,), DT, seed=3, smooth_s=(0.5,))
    c = GaussMarkov((0.1,), (2.0,), DT, seed=4, smooth_s=(0.5,))
    ks = [0, 4, 8, 20, 400, 404]
    va, vb, vc = [a.at(k) for k in ks], [b.at(k) for k in ks], [c.at(k) for k in ks]
    assert va == vb
    assert va != vc
    assert a.at(404) == va[-1]            # asking again for the same step does not advance it


def test_gauss_markov_gives_the_same_drift_however_the_steps_are_asked_for():
    # GIVEN two three-axis drifts of one seed (the fitted horizontal and vertical drift)
    std, tau, smooth = (0.178, 0.178, 0.099), (3.85, 3.85, 2.26), (1.0, 1.0, 0.86)
    every_step = GaussMarkov(std, tau, DT, seed=3, smooth_s=smooth)
    sampled = GaussMarkov(std, tau, DT, seed=3, smooth_s=smooth)
    # WHEN one is asked at every step and the other only at the steps a stream happened to
    # sample (at 100 Hz from one offset, then from another, as a client's requests can make it)
    ks = list(range(0, 300, 10)) + list(range(307, 2000, 4)) + [2000]
    by_step = {k: every_step.at(k) for k in range(2001)}
    # THEN both give the same drift at every step asked for (the draws go step by step, every
    # axis in each step, not axis by axis per call)
    assert all(sampled.at(k) == by_step[k] for k in ks)


def test_a_samples_white_noise_depends_on_its_step_not_on_the_steps_sampled_before():
    # GIVEN two telemetry models of one seed (px4-sih.yaml's estimator model) on one vehicle
    tm1, tm2 = _model(), _model()
    v = _vehicle(on_ground=False)
    for tm in (tm1, tm2):
        tm.attach(v)
    # WHEN one has built samples at steps the other has not (another stream schedule)
    for k in range(0, 1000, 3):
        tm1.sample(k)
    for k in range(0, 1000, 10):
        tm2.sample(k)
    # THEN the sample of a later step is the same in both: noise and drift
    assert tm1.sample(1000) == tm2.sample(1000)
    assert tm1.sample(1004) == tm2.sample(1004)


def _model(**over):
    cfg = load_config(default_config_path("px4-sih.yaml")).sitl.noise
    return TelemetryModel(cfg.__class__(**{**cfg.__dict__, **over}), DT)


def _vehicle(on_ground):
    x = (1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return SimpleNamespace(x=x, acc_enu=(0.0, 0.0, 0.0), P=SimpleNamespace(gravity_m_s2=9.81),
                           on_ground=on_ground)


def test_the_drift_grows_in_flight_only_and_ties_the_velocity_error_to_it():
    # GIVEN px4-sih.yaml's estimator model without its white noise
    tm = _model(pos_std_m=(0.0,) * 3, vel_std_m_s=(0.0,) * 3, att_std_rad=0.0,
                vel_drift_std_m_s=(0.0,) * 3)
    v = _vehicle(on_ground=True)
    tm.attach(v)
    # WHEN it sits on the ground for 10 s: the report is the truth (NED 2, 1, -3)
    for k in range(0, 10_000, 4):
        s = tm.sample(k)
    assert s.pos_ned == (2.0, 1.0, -3.0) and s.vel_ned == (0.0, 0.0, 0.0)
    # THEN in flight the position drifts and the velocity error is the configured gain times it
    v.on_ground = False
    errs = []
    for k in range(10_000, 40_000, 4):
        s = tm.sample(k)
        errs.append([p - t for p, t in zip(s.pos_ned, (2.0, 1.0, -3.0))] + list(s.vel_ned))
    e = np.array(errs)
    assert np.all(np.abs(e[-1, :3]) > 1e-4)
    gain = tm.cfg.vel_drift_pos_gain_per_s
    for a in range(3):
        assert np.allclose(e[:, 3 + a], gain[a] * e[:, a])
    # AND back on the ground it is held where it was
    v.on_ground = True
    held = tm.sample(40_000).pos_ned
    assert tm.sample(45_000).pos_ned == held


def test_drifts_off_by_default_and_white_noise_of_a_seed_unchanged():
    # the white noise of configs/sitl-noisy.yaml's seed is what it was: the drifts draw from
    # their own stream, and are off (std 0) unless configured
    cfg = load_config(default_config_path("sitl-noisy.yaml")).sitl.noise
    assert cfg.pos_drift_std_m == (0.0, 0.0, 0.0) and cfg.vel_drift_std_m_s == (0.0, 0.0, 0.0)
    tm1 = TelemetryModel(cfg, DT)
    tm2 = TelemetryModel(cfg.__class__(**{**cfg.__dict__, "pos_drift_std_m": (0.1, 0.1, 0.1)}), DT)
    v = _vehicle(on_ground=True)
    for tm in (tm1, tm2):
        tm.attach(v)
    assert tm1.sample(0) == tm2.sample(0)


def test_an_attitude_bias_is_reported_and_px4s_loop_holds_the_biased_estimate_on_the_target():
    # GIVEN the PX4 SIH SITL with a large slow attitude bias (0.1 rad, 1000 s), airborne
    from plant_sitl import wire
    from plant_sitl.server import SitlServer
    from offboard.transport.codec import MavCodec
    cfg = load_config(default_config_path("px4-sih.yaml"),
                      ["sitl.noise.att_bias_std_rad=[0.1, 0.1, 0.1]",
                       "sitl.noise.att_bias_tau_s=[1000.0, 1000.0, 1000.0]",
                       "sitl.noise.att_std_rad=0.0"])
    srv = SitlServer(cfg)
    v = srv.vehicle
    v.x = v.x[:2] + (100.0,) + v.x[3:]                    # 100 m up, falling for the 2 s below
    v.on_ground = False
    srv.telemetry.att_bias_q(srv.clock.k)                   # the bias process starts here
    for _ in range(2000):
        srv.step()
    assert not v.on_ground
    k = srv.clock.k
    b = srv.telemetry.att_bias_q(k)
    # a bias has grown in flight: 2 s of a 0.1 rad, 1000 s process is about 0.006 rad per axis
    assert b is not None and 2.0 * math.acos(min(1.0, abs(b[0]))) > 1e-3
    # THEN the reported attitude is the truth times the bias (body frame)
    truth = wire.q_ned_frd_from_euler_enu(*srv.vehicle.x[6:9])
    rep = srv.snapshot().q_ned_frd
    assert np.allclose(rep, wire.qcanon(wire.qmul(truth, b)), atol=1e-9)
    # AND a level attitude target reaches the inner loop as the truth that makes the estimate level
    cli = MavCodec(245, 191)
    target = (1.0, 0.0, 0.0, 0.0)
    srv.receive("offboard", cli.encode(cli.mav.set_attitude_target_encode(
        srv.time_boot_ms, cfg.sitl.sysid, cfg.sitl.compid, 0b111, target, 0.0, 0.0, 0.0, 0.5)))
    att = srv.ap.sp.att
    q_true = wire.q_ned_frd_from_euler_enu(att.roll_rad, att.pitch_rad, att.yaw_rad)
    assert np.allclose(wire.qcanon(wire.qmul(q_true, b)), target, atol=1e-9)
    with pytest.raises(ConfigError, match=r"sitl\.noise\.att_bias_tau_s.*> 0"):
        load_config(default_config_path("px4-sih.yaml"), ["sitl.noise.att_bias_tau_s=[0, 1, 1]"])
