"""The SITL's own wire reading against the README's golden pairs (values hard-coded here, on
purpose not imported from offboard.frames)."""
import math

import numpy as np
import pytest

from offboard.config import load_config
from plant_sitl import wire

GOLDEN = [
    ((0.0, 0.0, 0.0), (0.707106781187, 0.0, 0.0, 0.707106781187)),
    ((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0, 0.0)),
    ((0.1, 0.0, 0.0), (0.706223081837, 0.035340609509, 0.035340609509, 0.706223081837)),
    ((0.0, 0.1, 0.0), (0.706223081837, 0.035340609509, -0.035340609509, 0.706223081837)),
    ((0.1, -0.2, 0.3), (0.802775128945, -0.019152836854, 0.109763405740, 0.585779187022)),
    ((0.3, 0.2, -2.5), (0.454159752822, -0.021625119986, -0.177160019173, -0.872860584921)),
]


@pytest.mark.parametrize("euler,q", GOLDEN)
def test_golden_pairs_both_ways(euler, q):
    np.testing.assert_allclose(wire.q_ned_frd_from_euler_enu(*euler), q, atol=1e-11)
    np.testing.assert_allclose(wire.euler_enu_from_q_ned_frd(q), euler, atol=1e-11)
    # the antipodal quaternion is the same attitude
    np.testing.assert_allclose(wire.euler_enu_from_q_ned_frd(tuple(-c for c in q)), euler, atol=1e-11)


def test_vectors_and_meaning():
    # GIVEN a vehicle pitched nose down in the paper frame, nose east
    q = wire.q_ned_frd_from_euler_enu(0.0, 0.2, 0.0)
    # THEN its FRD forward axis points east (NED y) and slightly down (NED z > 0)
    fwd = wire.qrot(q, (1.0, 0.0, 0.0))
    assert fwd[1] > 0.97 and fwd[2] > 0.19 and abs(fwd[0]) < 1e-12
    assert wire.ned_from_enu((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert wire.enu_from_ned((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)
    assert wire.yaw_ned_from_yaw_enu(0.0) == pytest.approx(math.pi / 2)
    assert wire.yaw_enu_from_yaw_ned(0.0) == pytest.approx(math.pi / 2)
    # NED Euler of the wire quaternion: paper pitch theta is NED pitch -theta
    r, p, y = wire.ned_euler_from_q_ned_frd(wire.q_ned_frd_from_euler_enu(0.1, 0.2, 0.0))
    assert (r, p, y) == pytest.approx((0.1, -0.2, math.pi / 2), abs=1e-12)


def test_rates_round_trip():
    e = (0.2, -0.3, 1.0)
    w = (0.5, -0.4, 0.3)
    er = wire.euler_rates_from_body_rates_flu(e, w)
    np.testing.assert_allclose(wire.body_rates_flu_from_euler_rates(e, er), w, atol=1e-12)


def test_thrust_models():
    cfg = load_config()          # flight.yaml: hover model, hover 0.5, 0.74 kg
    p = cfg.plant
    assert wire.thrust_n_from_norm(0.5, p) == pytest.approx(0.74 * 9.81)
    assert wire.thrust_n_from_norm(1.0, p) == pytest.approx(2 * 0.74 * 9.81)
    from dataclasses import replace
    p2 = replace(p, thrust_model=replace(p.thrust_model, kind="rotor_max"))
    assert wire.thrust_n_from_norm(1.0, p2) == pytest.approx(4 * 3.6297)
    assert wire.norm_from_thrust_n(4 * 3.6297 * 0.25, p2) == pytest.approx(0.25)


def test_mode_table():
    assert wire.custom_mode_of(wire.OFFBOARD) == 393216
    assert wire.custom_mode_of(wire.HOLD) == 50593792
    assert wire.custom_mode_of(wire.RTL) == 84148224
    assert wire.custom_mode_of(wire.LAND) == 100925440
    assert wire.custom_mode_of(wire.TAKEOFF) == 33816576
    assert wire.mode_of_custom(0x05040000) == (4, 5)
    assert wire.base_mode_of(wire.HOLD, True) == 157
    assert wire.base_mode_of(wire.OFFBOARD, True) == 145
    assert wire.base_mode_of(wire.OFFBOARD, False) == 17
    assert wire.mode_from_set_mode(4, 0) == wire.MISSION
    assert wire.mode_from_set_mode(4, 1) is None          # READY: unsupported
    assert wire.mode_from_set_mode(float("nan"), 0) is None
