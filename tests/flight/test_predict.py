"""The delay-compensation predictor (offboard/control/predict.py) against closed forms."""

import math
import random

import pytest

from offboard.control import attitude_to_thrust_vector
from offboard.control.predict import active_accel, observe_bias, observe_position, predict, thrust_accel

NO_DRAG = (0.0, 0.0, 0.0)


def test_zero_horizon_is_the_sample_itself():
    p, v = (1.0, 2.0, 3.0), (0.1, 0.2, 0.3)
    assert predict(p, v, 1000.0, 0.0, [(990.0, 5.0, 5.0, 5.0)], NO_DRAG) == (p, v)


def test_constant_command_is_uniform_acceleration():
    a = (0.3, -0.2, 0.1)
    hist = [(t, *a) for t in (900.0, 910.0, 920.0, 930.0, 940.0, 950.0, 960.0, 970.0, 980.0, 990.0)]
    p, v = predict((1.0, 2.0, 3.0), (0.5, 0.0, -0.5), 1000.0, 40.0, hist, NO_DRAG)
    h = 0.04
    for i, (p0, v0) in enumerate(((1.0, 0.5), (2.0, 0.0), (3.0, -0.5))):
        assert p[i] == pytest.approx(p0 + v0 * h + 0.5 * a[i] * h * h, abs=1e-15)
        assert v[i] == pytest.approx(v0 + a[i] * h, abs=1e-15)


def test_each_command_acts_from_its_sample_time_plus_the_delay():
    # H = 30 ms: at t = 1000 the command of 970 is active (970 + 30 = 1000), then 980's from
    # 1010 and 990's from 1020; the command of 1000 (not in the history yet) would act at 1030
    hist = [(960.0, 9.0, 0.0, 0.0), (970.0, 1.0, 0.0, 0.0), (980.0, 2.0, 0.0, 0.0),
            (990.0, 3.0, 0.0, 0.0)]
    p, v = predict((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1000.0, 30.0, hist, NO_DRAG)
    x, u = 0.0, 0.0
    for a in (1.0, 2.0, 3.0):
        x += u * 0.01 + 0.5 * a * 0.01 ** 2
        u += a * 0.01
    assert v[0] == pytest.approx(u, abs=1e-15) and p[0] == pytest.approx(x, abs=1e-15)


def test_before_any_command_the_vehicle_coasts_with_drag():
    p, v = predict((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 1000.0, 20.0, [], (0.5, 0.0, 0.0))
    h = 0.02
    assert v[0] == pytest.approx(1.0 - 0.5 * h) and p[0] == pytest.approx(h - 0.25 * h * h)


def test_thrust_accel_is_eq3_over_mass_minus_gravity():
    assert thrust_accel(0.0, 0.0, 1.2, 0.74 * 9.81, 0.74, 9.81) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    rnd = random.Random(3)
    for _ in range(200):
        r, pt, y = rnd.uniform(-0.6, 0.6), rnd.uniform(-0.6, 0.6), rnd.uniform(-math.pi, math.pi)
        f = rnd.uniform(0.0, 15.0)
        ux, uy, uz = attitude_to_thrust_vector(r, pt, y, f)
        assert thrust_accel(r, pt, y, f, 0.74, 9.81) == pytest.approx((ux / 0.74, uy / 0.74, uz / 0.74 - 9.81), abs=1e-12)


def test_finite_inputs_give_finite_predictions():
    rnd = random.Random(5)
    for _ in range(500):
        hist = sorted((rnd.uniform(0, 1000), *(rnd.uniform(-50, 50) for _ in range(3))) for _ in range(rnd.randrange(0, 30)))
        p, v = predict(tuple(rnd.uniform(-1e3, 1e3) for _ in range(3)), tuple(rnd.uniform(-30, 30) for _ in range(3)),
                       1000.0, rnd.uniform(0, 200), hist, (7.5e-4,) * 3)
        assert all(map(math.isfinite, p + v))


def test_a_bias_is_a_constant_acceleration_added_to_every_command():
    a, b = (0.3, -0.2, 0.1), (0.5, 0.0, -1.0)
    hist = [(t, *a) for t in (900.0, 950.0, 990.0)]
    p, v = predict((1.0, 2.0, 3.0), (0.5, 0.0, -0.5), 1000.0, 40.0, hist, NO_DRAG, bias=b)
    h = 0.04
    for i, (p0, v0) in enumerate(((1.0, 0.5), (2.0, 0.0), (3.0, -0.5))):
        assert p[i] == pytest.approx(p0 + v0 * h + 0.5 * (a[i] + b[i]) * h * h, abs=1e-15)
        assert v[i] == pytest.approx(v0 + (a[i] + b[i]) * h, abs=1e-15)
    # no bias given: the prediction is the one without (bit for bit)
    assert predict((1.0, 2.0, 3.0), (0.5, 0.0, -0.5), 1000.0, 40.0, hist, NO_DRAG) == \
        predict((1.0, 2.0, 3.0), (0.5, 0.0, -0.5), 1000.0, 40.0, hist, NO_DRAG, None)


def test_active_accel_is_the_command_acting_after_the_delay():
    hist = [(900.0, 1.0, 0.0, 0.0), (950.0, 2.0, 0.0, 0.0), (990.0, 3.0, 0.0, 0.0)]
    assert active_accel(hist, 1000.0, 40.0) == (2.0, 0.0, 0.0)     # 950 + 40 <= 1000 < 990 + 40
    assert active_accel(hist, 1000.0, 5.0) == (3.0, 0.0, 0.0)
    assert active_accel(hist, 1000.0, 200.0) == (0.0, 0.0, 0.0)    # none acts yet


def test_the_observer_finds_a_model_mismatch():
    # GIVEN a vehicle whose commands give 1.5 m/s^2 less than the model says (a heavier one)
    # and drag the model knows
    k, dt, a_cmd, true_bias = (1.0, 1.0, 1.0), 0.01, (0.0, 0.0, 2.0), (0.0, 0.0, -1.5)
    v, vm, b = [0.0, 0.0, 0.0], (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    for _ in range(1000):                       # 10 s, observer at 1.5 rad/s
        v = [v[i] + dt * (a_cmd[i] + true_bias[i] - k[i] * v[i]) for i in range(3)]
        vm, b = observe_bias(vm, b, v, a_cmd, k, dt, 1.5)
    # THEN its bias estimate is the mismatch, and the model velocity the vehicle's
    assert b == pytest.approx(true_bias, abs=1e-3)
    assert vm == pytest.approx(v, abs=1e-3)


def _drifting_estimate(n, dt):
    """A vehicle accelerating at 1 m/s^2 north and the estimate of it an estimator like EKF2
    reports: the position offset by a slow drift d, the velocity wrong by 1.2 d + 0.1 m/s
    (inconsistent with the reported position's derivative)."""
    out = []
    for k in range(n):
        t = k * dt
        d = 0.2 * math.sin(0.3 * t)
        p, v = 0.5 * t * t, t
        out.append(((0.0, p + d, 0.0), (0.0, v + 1.2 * d + 0.1, 0.0),
                    (0.0, v + 0.06 * math.cos(0.3 * t), 0.0)))   # the last: d(reported pos)/dt
    return out


def test_the_position_observer_gives_the_reported_positions_derivative():
    # GIVEN an estimate whose reported velocity disagrees with its positions by up to 0.34 m/s,
    # a model that knows the 1 m/s^2 but not the 0.5 m/s^2 of mismatch
    dt, st = 0.01, ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    errs, rep_errs = [], []
    for k, (pos, vel, dpos) in enumerate(_drifting_estimate(3000, dt)):
        st = observe_position(st, pos, (0.0, 0.5, 0.0), NO_DRAG, dt, 2.0)
        if k > 1500:                                 # after 15 s
            errs.append(abs(st[1][1] - dpos[1]))
            rep_errs.append(abs(vel[1] - dpos[1]))
    # THEN its velocity follows the positions' derivative (not the reported velocity) and its
    # acceleration state holds the mismatch
    assert max(errs) < 0.02 and max(rep_errs) > 0.3
    assert st[2][1] == pytest.approx(0.5, abs=0.05)

