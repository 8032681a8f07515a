"""The plant (eqs. 1-2): RK4 against its generic oracle and analytic solutions, mixing,
rotor limits, disturbances, ground contact."""
import math

import numpy as np
import pytest

from offboard.config import load_config
from plant_sitl.disturbance import Disturbance
from plant_sitl.dynamics import (Rk4Plant, deriv, ground_contact, hover_input, mix, mix_rotors,
                                 mixer_geometry, plant_params, rk4_generic, tilt_rad)
from tests.conftest import CONFIGS

FLIGHT = load_config(CONFIGS / "flight.yaml")
PAPER = load_config(CONFIGS / "paper.yaml")


def test_hover_input_is_an_equilibrium():
    P = plant_params(PAPER.plant)
    x = (1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0)
    dx = deriv(x, hover_input(P), (0.0,) * 6, P)
    assert dx == pytest.approx((0.0,) * 12, abs=1e-15)
    step = Rk4Plant(P, 0.001).step
    y = x
    for _ in range(1000):
        y = step(y, hover_input(P), (0.0,) * 6)
    assert y == pytest.approx(x, abs=1e-12)


def test_fast_rk4_equals_the_generic_oracle():
    P = plant_params(FLIGHT.plant)
    step = Rk4Plant(P, 0.001).step
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = tuple(rng.normal(0, 1, 12))
        u = (float(rng.uniform(0, 15)),) + tuple(rng.normal(0, 0.2, 3)) + (float(rng.normal(0, 10)),)
        d = tuple(rng.normal(0, 0.3, 6))
        assert step(x, u, d) == pytest.approx(rk4_generic(x, u, d, 0.001, P), rel=1e-12, abs=1e-14)


def test_vertical_motion_matches_the_analytic_solution_with_linear_drag():
    """z'' = -k/m z' + u/m - g with constant u: z'(t) = a/k' (1 - e^{-k' t}), a = u/m - g."""
    P = plant_params(FLIGHT.plant)._replace(drag_lin_over_m=(0.5, 0.5, 0.5))
    step = Rk4Plant(P, 0.001).step
    u = (1.2 * P.mass_kg * P.gravity_m_s2, 0.0, 0.0, 0.0, 0.0)
    x = (0.0,) * 12
    for _ in range(2000):
        x = step(x, u, (0.0,) * 6)
    a = u[0] / P.mass_kg - P.gravity_m_s2
    k, t = 0.5, 2.0
    assert x[5] == pytest.approx(a / k * (1 - math.exp(-k * t)), rel=1e-10)
    assert x[2] == pytest.approx(a / k * (t - (1 - math.exp(-k * t)) / k), rel=1e-10)


def test_mix_inverts_eq2_and_clips_rotors():
    P = plant_params(FLIGHT.plant)
    u, sat = mix(P, 7.0, 0.01, -0.02, 0.003)
    assert not sat and u[:4] == (7.0, 0.01, -0.02, 0.003)
    # eq. 2 forward from the rotor commands gives back the input
    kt, l, kd = P.thrust_coeff, P.arm_length_m, P.torque_coeff
    a, b, c, d = 7.0 / kt, 0.01 / (kt * l), -0.02 / (kt * l), 0.003 / kd
    w1, w3 = 0.5 * (0.5 * (a + d) + c), 0.5 * (0.5 * (a + d) - c)
    w2, w4 = 0.5 * (0.5 * (a - d) + b), 0.5 * (0.5 * (a - d) - b)
    assert kt * (w1 + w2 + w3 + w4) == pytest.approx(7.0)
    assert kt * l * (w2 - w4) == pytest.approx(0.01)
    assert kt * l * (w1 - w3) == pytest.approx(-0.02)
    assert kd * (w1 - w2 + w3 - w4) == pytest.approx(0.003)
    # beyond the per-rotor maximum: clipped, and the realised thrust is at most 4 x max
    u, sat = mix(P, 100.0, 0.0, 0.0, 0.0)
    assert sat and u[0] == pytest.approx(4 * FLIGHT.plant.rotor_thrust_max_n)
    u, sat = mix(P, -5.0, 0.0, 0.0, 0.0)
    assert sat and u[0] == pytest.approx(0.0)
    # the paper has no limits
    assert mix(plant_params(PAPER.plant), 1e4, 5.0, 5.0, 5.0)[1] is False



def test_another_allocation_is_the_same_mixer_with_other_numbers():
    """An X frame (rotors on the diagonals) as data: the mixer's rotor commands are the
    inverse of that frame's forward allocation M, and a clipped demand comes back as M applied
    to the clipped rotors."""
    P = plant_params(FLIGHT.plant)
    h = math.sqrt(0.5)
    forward = ((-h, h, 1.0), (h, -h, 1.0), (h, h, -1.0), (-h, -h, -1.0))   # (roll, pitch, yaw)
    M = np.array([[1.0] * 4] + [[row[k] for row in forward] for k in range(3)])
    inverse = tuple(tuple(r) for r in np.linalg.inv(M))     # row i: rotor i's Omega per demand
    spin = (1.0, 1.0, -1.0, -1.0)
    geo = tuple(mixer_geometry(P, inverse, forward, spin))
    kt, kt_l, ktau = P.thrust_coeff, P.thrust_coeff * P.arm_length_m, P.torque_coeff
    scale = np.array([kt, kt_l, kt_l, ktau])
    for demand in ((7.0, 0.01, -0.02, 0.003), (9.0, -0.05, 0.04, -0.01)):
        omega = np.linalg.inv(M) @ (np.array(demand) / scale)
        *u, ob, sat = mix_rotors(geo, *demand)
        assert not sat and tuple(u) == demand
        assert ob == pytest.approx(float(np.dot(spin, omega)), rel=1e-12)
    lo, hi = P.rotor_thrust_min_n / kt, P.rotor_thrust_max_n / kt
    demand = (10.0, 0.0, 0.9 * hi * kt_l, 0.0)              # more pitch than two rotors give
    omega = np.clip(np.linalg.inv(M) @ (np.array(demand) / scale), lo, hi)
    *u, ob, sat = mix_rotors(geo, *demand)
    assert sat
    assert u == pytest.approx(list(scale * (M @ omega)), rel=1e-12, abs=1e-12)
    assert ob == pytest.approx(float(np.dot(spin, omega)), rel=1e-12)

def test_scales_change_the_truth_only():
    cfg = load_config(CONFIGS / "flight.yaml", ["plant.mass_scale=1.3", "plant.inertia_scale=2"])
    P = plant_params(cfg.plant)
    assert P.mass_kg == pytest.approx(1.3 * cfg.vehicle.mass_kg)
    assert P.inertia_kg_m2 == pytest.approx(tuple(2 * j for j in cfg.vehicle.inertia_kg_m2))


def test_disturbances():
    cfg = PAPER.scenario.disturbance
    d = Disturbance(cfg, 0.001)
    # the paper's sinusoids at t = 1 s
    s = cfg.sinusoid
    got = d.at(1000, 1.0)
    a, b = math.sin(s.pos_freq_rad_s * 1.0), math.sin(s.att_freq_rad_s * 1.0)
    assert got == pytest.approx(tuple(v * a for v in s.pos_amp_m_s2)
                                + tuple(v * b for v in s.att_amp_rad_s2), rel=1e-12)
    table = d.table(2001)
    assert np.allclose(np.asarray(table[1000]), np.asarray(got))
    # scale multiplies everything, 0 switches it off
    c5 = load_config(CONFIGS / "paper.yaml", ["scenario.disturbance.scale=5"]).scenario.disturbance
    assert np.allclose(np.asarray(Disturbance(c5, 0.001).at(1000, 1.0)), 5 * np.asarray(got))
    c0 = load_config(CONFIGS / "paper.yaml", ["scenario.disturbance.scale=0"]).scenario.disturbance
    assert Disturbance(c0, 0.001).at(1000, 1.0) == pytest.approx((0.0,) * 6)
    # constant wind
    cw = load_config(CONFIGS / "paper.yaml", ["scenario.disturbance.sinusoid=null",
                                              "scenario.disturbance.wind_m_s2=[0.5, -0.2, 0.0]"])
    assert Disturbance(cw.scenario.disturbance, 0.001).at(5, 0.005)[:3] == pytest.approx((0.5, -0.2, 0.0))


def test_gusts_are_seeded_and_have_the_configured_size():
    def gusts(seed):
        c = load_config(CONFIGS / "flight.yaml", ["scenario.disturbance.sinusoid=null",
                                                  "scenario.disturbance.gusts={std_m_s2: [0.3, 0.3, 0.3], tau_s: 0.5, seed: %d}" % seed])
        d = Disturbance(c.scenario.disturbance, 0.001)
        return np.asarray(d.table(20000))[:, :3]
    a, b, c = gusts(1), gusts(1), gusts(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.15 < a.std() < 0.45


def test_ground_contact_and_tilt():
    x = (0.0, 0.0, -0.1, 1.0, 1.0, -2.0, 0.2, 0.1, 0.5, 1.0, 1.0, 1.0)
    y, on = ground_contact(x)
    assert on and y[2] == 0.0 and y[5] == 0.0 and y[8] == 0.5 and y[6:8] == (0.0, 0.0)
    assert ground_contact((0, 0, 1.0) + (0.0,) * 9)[1] is False
    assert tilt_rad(0.3, 0.0) == pytest.approx(0.3)
    assert tilt_rad(0.3, 0.4) == pytest.approx(math.acos(math.cos(0.3) * math.cos(0.4)))
