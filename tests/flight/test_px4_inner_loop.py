"""PX4's inner loop as laws (offboard/control/px4_inner.py): signs, limits, integrator rules,
filters, allocation and motor lag against closed-form values; the whole loop closes on the
plant; the compiled kernel computes the same floats as CPython."""

import math

import pytest

from offboard.control.compile import jit_disabled, kernel, numba_available
from offboard.control.px4_inner import (SIH_QUADX_DEFAULTS, desaturation_gain, loop_rate_hz,
                                        lpf2p_reset, lpf2p_step, px4_allocate,
                                        px4_attitude_rates, px4_inner_gains, px4_inner_initial,
                                        px4_inner_step, quat_from_euler, rate_integral)

G = px4_inner_gains()
LEVEL = quat_from_euler(0.0, 0.0, 0.0)
NAN = math.nan


def test_loop_rate_is_sih_lockstep_250_hz():
    # GIVEN the SIH airframe's IMU_GYRO_RATEMAX 800 and IMU_INTEG_RATE 250
    # THEN SIH steps (and PX4 controls) at min(800, 250) = 250 Hz
    assert loop_rate_hz({}) == 250.0
    assert loop_rate_hz({"IMU_INTEG_RATE": 400}) == 400.0


def test_roll_error_gives_p_times_quaternion_error_with_the_right_sign():
    # GIVEN a level vehicle and a roll setpoint of +0.1 rad (no yaw change)
    qd = quat_from_euler(0.1, 0.0, 0.0)
    # WHEN the attitude law runs
    r = px4_attitude_rates(G, LEVEL, qd, NAN)
    # THEN roll rate = MC_ROLL_P x 2 sin(0.1 / 2), positive (towards the setpoint); no pitch/yaw
    assert r[0] == pytest.approx(4.0 * 2.0 * math.sin(0.05), rel=1e-12)
    assert abs(r[1]) < 1e-15 and abs(r[2]) < 1e-15
    # and a negative pitch setpoint (paper frame: nose up) gives a negative pitch rate
    assert px4_attitude_rates(G, LEVEL, quat_from_euler(0.0, -0.1, 0.0), NAN)[1] < 0.0


def test_yaw_error_is_weighted_and_its_gain_compensated():
    # GIVEN a yaw error of 0.2 rad, level: PX4 scales the yaw angle by MC_YAW_WEIGHT (0.4)
    # and divides MC_YAW_P (2.8) by the same weight
    r = px4_attitude_rates(G, LEVEL, quat_from_euler(0.0, 0.0, 0.2), NAN)
    # THEN yaw rate = (2.8 / 0.4) x 2 sin(0.4 x 0.2 / 2)
    assert r[2] == pytest.approx(7.0 * 2.0 * math.sin(0.04), rel=1e-12)
    assert G.att_p[2] == pytest.approx(2.8 / 0.4)


def test_tilt_is_prioritised_over_yaw():
    # GIVEN roll and yaw errors together; WHEN the yaw weight is 0 (reduced attitude only)
    g0 = px4_inner_gains({"MC_YAW_WEIGHT": 0.0})
    r = px4_attitude_rates(g0, LEVEL, quat_from_euler(0.1, 0.0, 0.5), NAN)
    # THEN the demand is the pure tilt error, about the setpoint's (yawed) roll axis
    # (cos 0.5, sin 0.5, 0) seen from the current body, and nothing turns the heading
    assert r[0] == pytest.approx(4.0 * 2.0 * math.sin(0.05) * math.cos(0.5), rel=1e-9)
    assert r[1] == pytest.approx(4.0 * 2.0 * math.sin(0.05) * math.sin(0.5), rel=1e-9)
    assert abs(r[2]) < 1e-12


def test_rate_setpoints_are_limited_by_mc_rate_max():
    # GIVEN a large roll error with a stiff MC_ROLL_P
    g = px4_inner_gains({"MC_ROLL_P": 20.0})
    r = px4_attitude_rates(g, LEVEL, quat_from_euler(1.0, 0.0, 0.0), NAN)
    # THEN the roll rate setpoint stops at MC_ROLLRATE_MAX = 220 deg/s
    assert r[0] == pytest.approx(math.radians(220.0), rel=1e-12)


def test_yaw_rate_feed_forward_is_about_the_world_vertical():
    # GIVEN the attitude already at its setpoint, rolled by 0.3 rad, and a yaw-rate
    # feed-forward of 0.5 rad/s
    q = quat_from_euler(0.3, 0.0, 0.0)
    r = px4_attitude_rates(G, q, q, 0.5)
    # THEN the rate setpoint is 0.5 x the world z axis in body axes: (0, sin 0.3, cos 0.3)
    assert r[0] == pytest.approx(0.0, abs=1e-12)
    assert r[1] == pytest.approx(0.5 * math.sin(0.3), rel=1e-9)
    assert r[2] == pytest.approx(0.5 * math.cos(0.3), rel=1e-9)
    # and NaN (SET_ATTITUDE_TARGET with body rates ignored) adds nothing
    assert px4_attitude_rates(G, q, q, NAN) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_integrator_clamps_at_int_lim_and_respects_saturation():
    # GIVEN a constant roll-rate error of 1 rad/s for 10 s at 250 Hz
    i = 0.0
    for _ in range(2500):
        i = rate_integral(G, 0, i, 1.0, False, False, 0.004)
    # THEN the integral stops at MC_RR_INT_LIM = 0.3
    assert i == pytest.approx(0.3)
    # WHEN the allocator reports positive roll saturation THEN it does not grow further...
    assert rate_integral(G, 0, 0.1, 1.0, True, False, 0.004) == 0.1
    # ...but may unwind (I x e x dt x i_factor = 0.2 x -1 x 0.004 x (1 - (1 / 400 deg)^2))
    f = 1.0 - (1.0 / math.radians(400.0)) ** 2
    assert rate_integral(G, 0, 0.1, -1.0, True, False, 0.004) == pytest.approx(0.1 - 0.0008 * f,
                                                                                rel=1e-12)
    # AND at a 400 deg/s error the I gain is faded out completely
    assert rate_integral(G, 0, 0.1, math.radians(400.0), False, False, 0.004) == pytest.approx(0.1)


def test_gyro_filter_and_d_term_filter_step_responses():
    # GIVEN PX4's 2nd-order Butterworth at 40 Hz on a 250 Hz gyro, from rest
    c = G.gyro_lpf
    d1 = d2 = 0.0
    ys = []
    for _ in range(250):
        y, d1, d2 = lpf2p_step(c, d1, d2, 1.0)
        ys.append(y)
    # THEN the first output is b0 = ohm^2 / (1 + sqrt2 ohm + ohm^2), ohm = tan(pi 40 / 250),
    ohm = math.tan(math.pi * 40.0 / 250.0)
    assert ys[0] == pytest.approx(ohm * ohm / (1.0 + math.sqrt(2.0) * ohm + ohm * ohm), rel=1e-12)
    # a Butterworth's ~4 % overshoot, unit DC gain
    assert 1.02 < max(ys) < 1.06
    assert ys[-1] == pytest.approx(1.0, abs=1e-9)
    # and reset puts it at steady state
    d = lpf2p_reset(c, 0.7)
    assert lpf2p_step(c, d, d, 0.7)[0] == pytest.approx(0.7, rel=1e-12)
    # AND the D-term AlphaFilter at 20 Hz: alpha = dt / (dt + 1 / (2 pi 20))
    assert G.dgyro_alpha == pytest.approx(0.004 / (0.004 + 1.0 / (2.0 * math.pi * 20.0)))


def test_allocation_hover_and_torque_scale():
    # GIVEN a collective of 0.5 and no torque THEN each motor gets 0.5
    assert px4_allocate(G.mix, 0.5, 0.0, 0.0, 0.0) == pytest.approx((0.5,) * 4)
    # WHEN a normalised roll torque of 0.1 is asked THEN SIH's rotors give
    # 2 sqrt(2) SIH_L_ROLL SIH_T_MAX x 0.1 = 0.2828 N m, and the same collective thrust
    u = px4_allocate(G.mix, 0.5, 0.1, 0.0, 0.0)
    assert sum(w * x for w, x in zip(G.wrench[0], u)) == pytest.approx(0.2 * math.sqrt(8.0) * 0.5 * 0.1 * 5.0 / 0.5)
    assert sum(u) == pytest.approx(2.0)
    # and a yaw torque of 0.1: 4 SIH_Q_MAX x 0.1 = 0.04 N m
    u = px4_allocate(G.mix, 0.5, 0.0, 0.0, 0.1)
    assert sum(w * x for w, x in zip(G.wrench[2], u)) == pytest.approx(0.04)


def test_airmode_off_reduces_thrust_to_keep_roll():
    # GIVEN collective 0.95 and roll 0.2: the mix asks 0.95 +- 0.1414 per motor
    u = px4_allocate(G.mix, 0.95, 0.2, 0.0, 0.0)
    # THEN thrust is reduced (never raised) so the top motors sit at 1 and roll is kept whole
    assert max(u) == pytest.approx(1.0)
    assert min(u) == pytest.approx(1.0 - 2.0 * 0.2 / math.sqrt(2.0))
    assert sum(w * x for w, x in zip(G.wrench[0], u)) == pytest.approx(math.sqrt(8.0) * 0.2 * 0.2 * 5.0)
    # AND near zero thrust the thrust is not raised: roll is cut instead
    u = px4_allocate(G.mix, 0.05, 0.2, 0.0, 0.0)
    assert min(u) == 0.0 and sum(u) < 4 * 0.05 + 1e-12
    # the desaturation gain of an unsaturated set is zero
    assert desaturation_gain((1.0, 1.0, 1.0, 1.0), (0.5, 0.5, 0.5, 0.5), 0.0, 1.0) == 0.0


def test_motor_lag_is_sih_first_order():
    # GIVEN SIH_T_TAU 50 ms at 250 Hz: alpha = 0.004 / 0.05 = 0.08 per cycle
    assert G.motor_alpha == pytest.approx(0.08)
    # WHEN the collective steps 0 -> 0.6 with no attitude error
    s = px4_inner_initial(G, (0.0, 0.0, 0.0), 0.0)
    for n in range(1, 26):
        s, (ut, *_), _, _ = px4_inner_step(G, s, LEVEL, (0.0, 0.0, 0.0), LEVEL, 0.6, NAN, 0.004, False)
    # THEN thrust = 4 T_MAX x 0.6 x (1 - 0.92^n)
    assert ut == pytest.approx(20.0 * 0.6 * (1.0 - 0.92 ** 25), rel=1e-12)


def test_the_loop_closes_on_the_plant_towards_the_setpoint():
    # GIVEN SIH's vehicle in hover and a roll setpoint of +0.1 rad (paper frame)
    from plant_sitl.dynamics import PlantParams, plant_constants, rk4_step
    P = PlantParams(1.0, 9.80665, (1.0, 1.0, 1.0), (0.025, 0.025, 0.03), 0.0,
                    (0.025, 0.025, 0.025), 1.0, 0.02, 0.2, 0.0, 5.0)
    c = plant_constants(P)
    x = (0.0, 0.0, 5.0) + (0.0,) * 9
    qd = quat_from_euler(0.1, -0.05, 0.0)
    s = px4_inner_initial(G, (0.0, 0.0, 0.0), 0.49)
    for _ in range(750):           # 3 s
        s, (ut, mx, my, mz), _, _ = px4_inner_step(G, s, quat_from_euler(*x[6:9]), x[9:12],
                                                   qd, 0.49, NAN, 0.004, False)
        for _ in range(4):
            x = rk4_step(c, 0.001, x, (ut, mx, my, mz, 0.0), (0.0,) * 6)
    # THEN roll and pitch settle on the setpoint (the rate integrators take the drag)
    assert x[6] == pytest.approx(0.1, abs=3e-3)
    assert x[7] == pytest.approx(-0.05, abs=3e-3)


def test_gains_follow_px4_parameters():
    # GIVEN MC_ROLLRATE_K 2 (PX4's ideal form) THEN P, I and D are all doubled
    g = px4_inner_gains({"MC_ROLLRATE_K": 2.0})
    assert g.rate_p[0] == pytest.approx(0.3) and g.rate_i[0] == pytest.approx(0.4)
    assert g.rate_d[0] == pytest.approx(0.006)
    # and unknown names keep the SIH defaults
    assert px4_inner_gains({"NOT_A_PARAM": 1.0}) == G
    assert SIH_QUADX_DEFAULTS["MC_ROLL_P"] == 4.0


@pytest.mark.skipif(not numba_available() or jit_disabled(), reason="numba is an extra ('fast')")
def test_compiled_inner_step_equals_cpython_bit_for_bit():
    # GIVEN a non-trivial state and setpoint WHEN stepped by CPython and by the compiled kernel
    def entry(g, s, q, rate, qd, thr, ys, dt, landed):
        return px4_inner_step(g, s, q, rate, qd, thr, ys, dt, landed)
    k = kernel(entry)
    s = px4_inner_initial(G, (0.1, -0.2, 0.05), 0.5)
    args = (quat_from_euler(0.05, -0.02, 1.0), (0.1, -0.2, 0.05), quat_from_euler(0.2, 0.1, 1.3),
            0.5, 0.3, 0.004, False)
    a = entry(G, s, *args)
    b = k(G, s, *args)
    # THEN every float is the same
    assert repr(tuple(a[0])) == repr(tuple(b[0])) and a[1:] == tuple(b[1:])
