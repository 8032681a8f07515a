"""The position and attitude laws against closed-form values, and their robustness to any
finite input (property tests over seeded random grids)."""
import math
import zlib
import random

import numpy as np
import pytest

from offboard.config import load_config
from offboard.control import (CONTROLLERS, AttitudeThrustCmd, CommandFilter, RefSample,
                              attitude_to_thrust_vector, build_attitude_law, build_position_law,
                              thrust_vector_to_attitude)
from offboard.control.attitude import wrap_pi
from offboard.control.position import limit_thrust_vector
from tests.conftest import CONFIGS

FLIGHT = load_config(CONFIGS / "flight.yaml")
PAPER = load_config(CONFIGS / "paper.yaml")


def _pos_law(cfg, controller="ann-tsmc"):
    return build_position_law(controller, cfg.position_controller, cfg.vehicle, cfg.baselines)


def _att_law(cfg, controller="ann-tsmc"):
    return build_attitude_law(controller, cfg.attitude_controller, cfg.vehicle, cfg.baselines)


# ---------------------------------------------------------------- eq. 6 and its inverse

def test_eq6_round_trip_on_a_grid():
    rnd = random.Random(6)
    for _ in range(2000):
        roll = rnd.uniform(-1.4, 1.4)
        pitch = rnd.uniform(-1.4, 1.4)
        yaw = rnd.uniform(-math.pi, math.pi)
        ut = rnd.uniform(0.1, 30.0)
        u = attitude_to_thrust_vector(roll, pitch, yaw, ut)
        r2, p2, ut2 = thrust_vector_to_attitude(*u, yaw)
        assert (r2, p2, ut2) == pytest.approx((roll, pitch, ut), abs=1e-9)


def test_eq6_closed_form_cases():
    # straight up: level; thrust along +x (east) with psi = 0: pitch = +atan(ux/uz), no roll
    assert thrust_vector_to_attitude(0.0, 0.0, 7.0, 0.3) == pytest.approx((0.0, 0.0, 7.0))
    r, p, ut = thrust_vector_to_attitude(1.0, 0.0, 1.0, 0.0)
    assert (r, p, ut) == pytest.approx((0.0, math.pi / 4, math.sqrt(2)))
    # thrust towards +y (north) with psi = 0 needs a negative roll (left wing down in FLU)
    r, p, _ = thrust_vector_to_attitude(0.0, 1.0, 1.0, 0.0)
    assert r == pytest.approx(-math.pi / 4) and p == pytest.approx(0.0)
    assert thrust_vector_to_attitude(0.0, 0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)


def test_limit_thrust_vector():
    # vertical clip to the minimum, horizontal limited by tilt
    ux, uy, uz, sat = limit_thrust_vector(3.0, 4.0, 0.1, 1.0, 20.0, math.radians(45))
    assert sat and uz == 1.0 and math.hypot(ux, uy) == pytest.approx(1.0)
    # vertical priority: horizontal gets what is left of thrust_max
    ux, uy, uz, sat = limit_thrust_vector(10.0, 0.0, 9.0, 0.0, 10.0, None)
    assert sat and uz == 9.0 and ux == pytest.approx(math.sqrt(100 - 81))
    # inside every limit: untouched
    assert limit_thrust_vector(0.1, 0.2, 7.0, 0.5, 12.0, 0.5) == (0.1, 0.2, 7.0, False)


# ---------------------------------------------------------------- hover equilibria

@pytest.mark.parametrize("cfg", [FLIGHT, PAPER], ids=["flight", "paper"])
@pytest.mark.parametrize("controller", ["ann-tsmc", "mb-tsmc", "linear-smc", "px4-cascade"])
def test_position_law_hovers_at_equilibrium(cfg, controller):
    law = _pos_law(cfg, controller)
    st = law.initial_state()
    yaw = 0.3
    ref = RefSample((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw, 0.0)
    meas = ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), yaw)
    cmd, st2, diag = law.step(st, meas, ref, 0.01)
    m, g = cfg.vehicle.mass_kg, cfg.vehicle.gravity_m_s2
    assert cmd.roll_rad == pytest.approx(0.0, abs=1e-12)
    assert cmd.pitch_rad == pytest.approx(0.0, abs=1e-12)
    assert cmd.yaw_rad == yaw
    # PX4's cascade believes g = 9.80665 and goes through its normalised thrust
    assert cmd.thrust_n == pytest.approx(m * g, rel=1e-3 if controller == "px4-cascade" else 1e-12)
    assert not diag.saturated


def test_position_ann_law_closed_form_off_equilibrium():
    """u = -m (W^T phi + c1 s + c2 sw(s) - g z) with W = 0 at the first step."""
    cfg = FLIGHT
    law = _pos_law(cfg)
    pc = cfg.position_controller
    e = (0.02, -0.01, 0.005)
    ed = (0.0, 0.01, -0.02)
    ref = RefSample((0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    meas = ((e[0], e[1], 2.0 + e[2]), ed, 0.0)
    cmd, _, diag = law.step(law.initial_state(), meas, ref, 0.01)
    m, g = cfg.vehicle.mass_kg, cfg.vehicle.gravity_m_s2
    u = []
    for i in range(3):
        s = ed[i] + pc.alpha[i] * abs(e[i]) ** pc.beta[i] * math.copysign(1.0, e[i])
        assert diag.s[i] == pytest.approx(s, rel=1e-12)
        sw = max(-1.0, min(1.0, s / pc.eps))
        u.append(-m * (pc.c1[i] * s + pc.c2[i] * sw - (g if i == 2 else 0.0)))
    roll, pitch, ut = thrust_vector_to_attitude(*u, 0.0)
    assert (cmd.roll_rad, cmd.pitch_rad, cmd.thrust_n) == pytest.approx((roll, pitch, ut), rel=1e-12)


def test_position_ann_feedforward_adds_the_reference_model_force():
    """feedforward: u = -m (W^T phi + c1 s + c2 sw(s) - g z) + m a_d + k v_d; off, the
    paper's law (the reference's motion enters only through e, e_dot)."""
    cfg = load_config(CONFIGS / "px4-sih.yaml", ["position_controller.tilt_max_rad=null"])
    assert cfg.position_controller.feedforward
    m, g, k = cfg.vehicle.mass_kg, cfg.vehicle.gravity_m_s2, cfg.vehicle.drag_lin_n_s_m
    vd, ad = (1.0, -0.5, 0.2), (0.3, 0.4, -0.1)
    ref = RefSample((0.0, 0.0, 2.0), vd, ad, 0.0, 0.0)
    meas = ((0.0, 0.0, 2.0), vd, 0.0)                  # on the reference: s = 0
    cmd, _, _ = _pos_law(cfg).step(_pos_law(cfg).initial_state(), meas, ref, 0.01)
    u = [m * ad[i] + k[i] * vd[i] + (m * g if i == 2 else 0.0) for i in range(3)]
    roll, pitch, ut = thrust_vector_to_attitude(*u, 0.0)
    assert (cmd.roll_rad, cmd.pitch_rad, cmd.thrust_n) == pytest.approx((roll, pitch, ut), rel=1e-12)
    off = load_config(CONFIGS / "px4-sih.yaml", ["position_controller.feedforward=false"])
    cmd0, _, _ = _pos_law(off).step(_pos_law(off).initial_state(), meas, ref, 0.01)
    assert (cmd0.roll_rad, cmd0.pitch_rad, cmd0.thrust_n) == pytest.approx((0.0, 0.0, m * g), abs=1e-12)


@pytest.mark.parametrize("controller", ["ann-tsmc", "mb-tsmc", "linear-smc", "px4-cascade"])
def test_attitude_law_zero_torque_at_equilibrium(controller):
    law = _att_law(FLIGHT, controller)
    st = law.initial_state()
    cmd = AttitudeThrustCmd(0.1, -0.05, 0.7, 7.0, 0.0)
    meas = ((0.1, -0.05, 0.7), (0.0, 0.0, 0.0))
    for _ in range(3):
        tau, st, diag = law.step(st, meas, cmd, 0.002)
    assert tau == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_attitude_law_restores_roll():
    law = _att_law(FLIGHT)
    tau, _, diag = law.step(law.initial_state(), ((0.1, 0.0, 0.0), (0.0, 0.0, 0.0)),
                            AttitudeThrustCmd(0.0, 0.0, 0.0, 7.0), 0.002)
    assert tau[0] < 0.0 and diag.s[0] > 0.0
    assert tau[1] == pytest.approx(0.0, abs=1e-12)


def test_attitude_yaw_error_is_wrapped():
    law = _att_law(FLIGHT)
    st = law.initial_state()
    # measured yaw just below +pi, reference just above -pi: the vehicle is 0.02 rad behind
    tau, _, diag = law.step(st, ((0.0, 0.0, math.pi - 0.01), (0.0, 0.0, 0.0)),
                            AttitudeThrustCmd(0.0, 0.0, -math.pi + 0.01, 7.0), 0.002)
    ac = FLIGHT.attitude_controller
    assert diag.s[2] == pytest.approx(-ac.alpha[2] * 0.02 ** ac.beta[2], rel=1e-9)
    assert tau[2] > 0.0
    assert wrap_pi(3 * math.pi) == pytest.approx(-math.pi)


def test_command_filter_tracks_a_step_without_overshoot():
    f = CommandFilter(50.0)
    x, xd = 0.0, 0.0
    xs = []
    for _ in range(400):
        x, xd, xdd = f.step(x, xd, 1.0, 0.0, 0.001)
        xs.append(x)
    assert max(xs) <= 1.0 + 1e-12
    assert xs[-1] == pytest.approx(1.0, abs=1e-6)
    # exact ZOH: x(t) = 1 - (1 + w t) e^{-w t}
    t = 0.1
    assert xs[99] == pytest.approx(1 - (1 + 50 * t) * math.exp(-50 * t), rel=1e-12)


def test_command_filter_follows_a_ramp_with_rate_feed_forward():
    f = CommandFilter(30.0)
    x, xd = 0.0, 0.5
    for k in range(1, 1001):
        x, xd, xdd = f.step(x, xd, 0.5 * (k - 1) * 0.001, 0.5, 0.001)  # u at the period start
    assert x == pytest.approx(0.5, abs=1e-12) and xd == pytest.approx(0.5, abs=1e-12)


def test_reset_forgets_the_weights():
    law = _pos_law(FLIGHT)
    st = law.initial_state()
    ref = RefSample((0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    for _ in range(20):
        _, st, _ = law.step(st, ((0.05, 0.0, 2.0), (0.0, 0.0, 0.0), 0.0), ref, 0.01)
    assert any(any(c) for c in st.weights)
    assert law.reset(st) == law.initial_state()
    _, st_frozen, _ = law.step(law.initial_state(), ((0.05, 0.0, 2.0), (0.0, 0.0, 0.0), 0.0),
                               ref, 0.01, adapt=False)
    assert st_frozen == law.initial_state()


# ---------------------------------------------------------------- property tests

def _rand_vec(rng, scale):
    kind = rng.integers(4)
    if kind == 0:
        return tuple(rng.normal(0, scale, 3))
    if kind == 1:
        return tuple(rng.choice([0.0, 1e-300, -1e-300, 1e-12, 1e6, -1e6], 3))
    if kind == 2:
        return tuple(rng.uniform(-1e4, 1e4, 3))
    return (0.0, 0.0, 0.0)


@pytest.mark.parametrize("cfgname", ["flight", "paper"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_no_finite_input_gives_a_non_finite_command(cfgname, controller):
    cfg = FLIGHT if cfgname == "flight" else PAPER
    # a stable seed (hash() of a str differs per process with PYTHONHASHSEED), in every message
    seed = zlib.crc32(f"{cfgname}/{controller}".encode())
    rng = np.random.default_rng(seed)
    pos, att = _pos_law(cfg, controller), _att_law(cfg, controller)
    ps, as_ = pos.initial_state(), att.initial_state()
    for i in range(400):
        ref = RefSample(_rand_vec(rng, 5), _rand_vec(rng, 3), _rand_vec(rng, 3),
                        float(rng.uniform(-4, 4)), float(rng.normal(0, 1)))
        meas = (_rand_vec(rng, 5), _rand_vec(rng, 3), float(rng.uniform(-4, 4)))
        dt = float(rng.choice([1e-4, 0.002, 0.01, 0.05]))
        cmd, ps, _ = pos.step(ps, meas, ref, dt)
        assert all(math.isfinite(v) for v in cmd), (f"seed {seed}", i, cmd)
        assert cmd.thrust_n >= 0.0, (f"seed {seed}", i, cmd)
        att_meas = (tuple(rng.uniform(-3, 3, 3)), _rand_vec(rng, 10))
        tau, as_, diag = att.step(as_, att_meas, cmd, dt)
        assert all(math.isfinite(v) for v in tau), (f"seed {seed}", i, tau)
        if cfg.attitude_controller.torque_max_nm is not None and controller != "px4-cascade":
            assert all(abs(t) <= m + 1e-12 for t, m in zip(tau, cfg.attitude_controller.torque_max_nm)), \
                (f"seed {seed}", i, tau)
        if i % 50 == 0:   # reset sometimes so huge excitations do not only test the bound
            ps, as_ = pos.reset(ps), att.reset(as_)


def test_flight_position_law_respects_tilt_and_thrust_limits():
    cfg = FLIGHT
    law = _pos_law(cfg)
    rng = np.random.default_rng(3)
    st = law.initial_state()
    pc = cfg.position_controller
    for _ in range(500):
        ref = RefSample(tuple(rng.normal(0, 5, 3)), tuple(rng.normal(0, 3, 3)),
                        tuple(rng.normal(0, 3, 3)), 0.0, 0.0)
        meas = (tuple(rng.normal(0, 5, 3)), tuple(rng.normal(0, 3, 3)), 0.0)
        cmd, st, _ = law.step(st, meas, ref, 0.01)
        tilt = math.acos(math.cos(cmd.roll_rad) * math.cos(cmd.pitch_rad))
        assert tilt <= pc.tilt_max_rad + 1e-9
        assert cmd.thrust_n <= pc.thrust_max_n + 1e-9
        assert cmd.thrust_n * math.cos(tilt) >= pc.thrust_min_n - 1e-9


# ---------------------------------------------------------------- purity with reused buffers

def test_law_steps_stay_pure_although_the_wrappers_reuse_their_weight_lists():
    """The CPython wrappers adapt the weights in lists they keep between steps (copy-on-write
    against the immutable state, rbf.LawBuffers): a returned state is never changed by later
    steps, and stepping again from an older state (not the one the lists hold) gives exactly
    what a fresh law gives from it."""
    pos, fresh_pos = _pos_law(FLIGHT), _pos_law(FLIGHT)
    att, fresh_att = _att_law(FLIGHT), _att_law(FLIGHT)
    ref = RefSample((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    cmd = AttitudeThrustCmd(0.01, -0.01, 0.0, 7.0, 0.0)
    ps, ast = pos.initial_state(), att.initial_state()
    p_states, a_states = [ps], [ast]
    for k in range(6):
        meas = ((0.01 * k, -0.02, 1.0 + 0.01 * k), (0.05, 0.0, -0.02), 0.0)
        _, ps, _ = pos.step(ps, meas, ref, 0.01)
        _, ast, _ = att.step(ast, ((0.0, 0.002 * k, 0.0), (0.01, 0.0, 0.0)), cmd, 0.002)
        p_states.append(ps)
        a_states.append(ast)
    assert p_states[-1].weights != p_states[0].weights        # the networks did adapt
    assert a_states[-1].weights != a_states[1].weights
    snapshot = [tuple(map(tuple, s.weights)) for s in p_states + a_states]
    meas = ((0.03, -0.02, 1.02), (0.05, 0.0, -0.02), 0.0)
    for old in (p_states[2], p_states[4], p_states[2]):       # older states, out of order
        assert pos.step(old, meas, ref, 0.01) == fresh_pos.step(old, meas, ref, 0.01)
    ameas = ((0.0, 0.004, 0.0), (0.01, 0.0, 0.0))
    for old in (a_states[3], a_states[5], a_states[3]):
        assert att.step(old, ameas, cmd, 0.002) == fresh_att.step(old, ameas, cmd, 0.002)
    assert [tuple(map(tuple, s.weights)) for s in p_states + a_states] == snapshot
    assert all(type(c) is tuple for s in p_states + a_states for c in s.weights)
