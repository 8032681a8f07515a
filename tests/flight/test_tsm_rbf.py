"""Terminal sliding surface, switching functions and the RBF network against closed forms."""
import math
import random

import pytest

from offboard.control.rbf import RbfNetwork
from offboard.control.tsm import make_switch, sat, sign, surface, surface_rate_term


def test_sign_and_sat():
    assert sign(2.0) == 1.0 and sign(-1e-300) == -1.0 and sign(0.0) == 0.0
    assert sat(3.0) == 1.0 and sat(-3.0) == -1.0 and sat(0.25) == 0.25


@pytest.mark.parametrize("kind", ["sign", "sat", "tanh"])
def test_switching_functions(kind):
    sw = make_switch(kind, 0.1)
    for s in (-5.0, -0.2, -0.05, 0.0, 0.05, 0.2, 5.0):
        expect = {"sign": sign(s), "sat": max(-1.0, min(1.0, s / 0.1)),
                  "tanh": math.tanh(s / 0.1)}[kind]
        assert sw(s) == pytest.approx(expect, abs=1e-15)
    assert sw(1e9) == pytest.approx(1.0) and sw(-1e9) == pytest.approx(-1.0)
    with pytest.raises(ValueError):
        make_switch("relay", 0.1)


def test_surface_closed_form():
    # s = e_dot + alpha |e|^beta sign(e)
    assert surface(0.25, 1.0, 2.0, 0.5) == pytest.approx(1.0 + 2.0 * 0.5)
    assert surface(-0.25, 1.0, 2.0, 0.5) == pytest.approx(1.0 - 2.0 * 0.5)
    assert surface(0.0, -0.3, 2.0, 0.5) == -0.3
    # odd in (e, e_dot)
    for e, ed in ((0.3, 0.1), (1.7, -2.0), (1e-6, 0.0)):
        assert surface(-e, -ed, 1.1, 0.7) == pytest.approx(-surface(e, ed, 1.1, 0.7))


def test_surface_rate_term_is_the_derivative_and_guarded():
    alpha, beta, e_min = 1.5, 0.6, 1e-3
    e, ed = 0.4, 0.7
    h = 1e-7
    # d/dt alpha |e|^beta sign(e) = alpha beta |e|^(beta-1) e_dot
    fd = (surface(e + h * ed, 0.0, alpha, beta) - surface(e - h * ed, 0.0, alpha, beta)) / (2 * h)
    assert surface_rate_term(e, ed, alpha, beta, e_min) == pytest.approx(fd, rel=1e-6)
    # the singularity guard: finite at e = 0, equal to the value at |e| = e_min
    at0 = surface_rate_term(0.0, ed, alpha, beta, e_min)
    assert math.isfinite(at0)
    assert at0 == pytest.approx(alpha * beta * e_min ** (beta - 1) * ed)


def _net(**kw):
    args = dict(nodes=5, n_inputs=6, centres=[-2, -1, 0, 1, 2], width=0.8,
                scale=[0.5, 0.5, 0.5, 2.0, 2.0, 2.0], gamma=3.0)
    args.update(kw)
    return RbfNetwork(**args)


def test_basis_matches_direct_formula():
    net = _net()
    rnd = random.Random(1)
    for _ in range(50):
        z = [rnd.uniform(-2, 2) for _ in range(6)]
        zn = [a / s for a, s in zip(z, [0.5, 0.5, 0.5, 2.0, 2.0, 2.0])]
        direct = [math.exp(-sum((a - c) ** 2 for a in zn) / (2 * 0.8 ** 2)) for c in net.centres]
        got = net.basis(z)
        for a, b in zip(got, direct):
            assert a == pytest.approx(b, rel=1e-12, abs=1e-300)


def test_basis_underflow_is_exactly_zero():
    net = _net(width=0.05)
    phi = net.basis([50.0, -50.0, 50.0, -50.0, 50.0, -50.0])
    assert phi == (0.0,) * 5


def test_output_is_w_transpose_phi():
    w = ((1.0, 0, 0, 0, 2.0), (0, 1.0, 0, 0, 0), (0, 0, 0, 0, -1.0))
    phi = (0.5, 0.25, 0.0, 0.0, 0.125)
    assert RbfNetwork.output(w, phi) == (0.75, 0.25, -0.125)


def test_update_is_euler_step_of_the_adaptive_law():
    net = _net(gamma=2.0)
    w = net.zero_weights()
    phi = (0.1, 0.2, 0.3, 0.4, 0.5)
    s = (1.0, -2.0, 0.5)
    w1 = net.update(w, phi, s, 0.01)
    for k in range(3):
        for j in range(5):
            assert w1[k][j] == pytest.approx(2.0 * 0.01 * phi[j] * s[k])
    # literal (printed) sign flips it
    w1l = _net(gamma=2.0, literal_sign=True).update(w, phi, s, 0.01)
    assert w1l[0][0] == pytest.approx(-w1[0][0])


def test_gamma_zero_freezes_and_leakage_decays():
    phi = (0.1, 0.2, 0.3, 0.4, 0.5)
    w = ((1.0,) * 5, (1.0,) * 5, (1.0,) * 5)
    assert _net(gamma=0.0).update(w, phi, (1.0, 1.0, 1.0), 0.01) is w
    leaky = _net(gamma=1.0, leakage=10.0)
    w1 = leaky.update(w, (0.0,) * 5, (0.0, 0.0, 0.0), 0.01)
    assert w1[0][0] == pytest.approx(1.0 - 1.0 * 0.01 * 10.0)


def test_projection_bounds_the_weights():
    net = _net(gamma=1e3, bound=2.0)
    w = net.zero_weights()
    for _ in range(100):
        w = net.update(w, (0.5,) * 5, (10.0, -10.0, 10.0), 0.01)
    assert RbfNetwork.norm(w) == pytest.approx(2.0, rel=1e-12)
    assert RbfNetwork.norm(w) <= 2.0 * (1 + 1e-12)


def test_constructor_refuses_mismatched_sizes():
    with pytest.raises(ValueError):
        RbfNetwork(3, 6, [0.0, 1.0], 0.5)
    with pytest.raises(ValueError):
        RbfNetwork(2, 6, [0.0, 1.0], 0.5, scale=[1.0, 2.0])
