"""Frames (against the README's golden pairs), trajectories (analytic derivatives against
finite differences) and the metrics."""
import math
import re

import numpy as np
import pytest

from offboard import frames
from offboard.config import load_config
from offboard.metrics import METRIC_KEYS, settle_time, total_variation_rate, tracking_metrics
from offboard.trajectory import figure8, hover, make_trajectory, offset, paper_helix, sample_table, waypoints
from tests.conftest import CONFIGS, REPO


def readme_golden_pairs():
    text = (REPO / "README.md").read_text()
    rows = re.findall(r"^\| \(([^)]*)\) \| \(([^)]*)\) \|", text, flags=re.M)
    env = {"pi": math.pi}
    pairs = []
    for e, q in rows:
        euler = tuple(float(eval(v, {"__builtins__": {}}, env)) for v in e.split(","))
        pairs.append((euler, tuple(float(v) for v in q.split(","))))
    return pairs


def test_readme_publishes_the_golden_pairs():
    pairs = readme_golden_pairs()
    assert len(pairs) >= 6
    assert len(pairs) == len(frames.GOLDEN_PAIRS)
    for (e1, q1), (e2, q2) in zip(pairs, frames.GOLDEN_PAIRS):
        assert e1 == pytest.approx(e2, abs=1e-12) and q1 == pytest.approx(q2, abs=1e-12)


@pytest.mark.parametrize("euler,q", readme_golden_pairs())
def test_golden_pairs_both_ways(euler, q):
    got = frames.q_ned_frd_from_paper_euler(*euler)
    sign = 1.0 if got[0] * q[0] >= 0 else -1.0   # q and -q are one rotation
    assert tuple(sign * v for v in got) == pytest.approx(q, abs=1e-11)
    assert frames.paper_euler_from_q_ned_frd(q) == pytest.approx(euler, abs=1e-10)


def test_quaternion_rotates_frd_into_ned():
    # paper roll 0, pitch 0.1 (nose down), yaw 0 (nose east): body forward (FRD x) points
    # east and slightly down in NED
    q = frames.q_ned_frd_from_paper_euler(0.0, 0.1, 0.0)
    w, x, y, z = q
    R = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    fwd_ned = [R[i][0] for i in range(3)]
    assert fwd_ned == pytest.approx([0.0, math.cos(0.1), math.sin(0.1)], abs=1e-12)


def test_vector_conversions():
    assert frames.enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert frames.ned_to_enu(frames.enu_to_ned((1.0, 2.0, 3.0))) == (1.0, 2.0, 3.0)
    assert frames.flu_to_frd((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    assert frames.frd_to_flu(frames.flu_to_frd((1.0, 2.0, 3.0))) == (1.0, 2.0, 3.0)
    assert frames.ned_yaw_from_paper_yaw(0.0) == pytest.approx(math.pi / 2)
    for psi in np.linspace(-3, 3, 13):
        assert frames.paper_yaw_from_ned_yaw(frames.ned_yaw_from_paper_yaw(psi)) == pytest.approx(psi)


def test_euler_rate_body_rate_round_trip():
    rng = np.random.default_rng(5)
    for _ in range(100):
        e = tuple(rng.uniform(-1.2, 1.2, 3))
        r = tuple(rng.normal(0, 2, 3))
        assert frames.euler_rates_from_body_rates_flu(e, frames.body_rates_flu_from_euler_rates(e, r)) \
            == pytest.approx(r, abs=1e-9)


def _check_derivatives(sample, ts):
    h = 1e-5
    for t in ts:
        a, b, c = sample(t - h), sample(t), sample(t + h)
        for i in range(3):
            assert b.vel_enu_m_s[i] == pytest.approx((c.pos_enu_m[i] - a.pos_enu_m[i]) / (2 * h), abs=1e-6)
            assert b.acc_enu_m_s2[i] == pytest.approx((c.vel_enu_m_s[i] - a.vel_enu_m_s[i]) / (2 * h), abs=1e-5)


def test_trajectory_derivatives_are_analytic():
    ts = np.linspace(0.13, 19.7, 23)
    _check_derivatives(paper_helix(), ts)
    _check_derivatives(figure8((0, 0, 2), (2, 1), 12.0), ts)
    wp = waypoints(((0, 0, 2), (2, 0, 2), (2, 2, 3)), 4.0)
    _check_derivatives(wp, [t for t in ts if abs(t % 4.0) > 1e-3 and t < 8])
    assert wp(100.0).pos_enu_m == (2, 2, 3) and wp(4.0).vel_enu_m_s == pytest.approx((0, 0, 0))


@pytest.mark.parametrize("sampler", [paper_helix(0.3), figure8((1, -1, 2), (2, 1), 12.0, 0.2),
                                     hover((1, 2, 3)), waypoints(((0, 0, 2), (2, 0, 2)), 4.0)],
                         ids=["paper", "figure8", "hover", "waypoints"])
def test_sample_table_rows_are_the_scalar_samples(sampler):
    t = np.arange(2001) * 0.005
    tab = sample_table(sampler, t)
    assert tab.shape == (len(t), 11) and tab.dtype == float
    rows = np.array([(*r[0], *r[1], *r[2], r[3], r[4]) for r in map(sampler, t.tolist())])
    # the vectorised helix and figure-8 run the same expressions on numpy's sin/cos
    np.testing.assert_allclose(tab, rows, rtol=0, atol=1e-13)
    assert sample_table(sampler, t[:0]).shape == (0, 11)


def test_paper_helix_is_section_3():
    r = paper_helix()(2.0)
    assert r.pos_enu_m == pytest.approx((0.5 * math.sin(1.0), 2 * math.cos(1.0), 4.0))


@pytest.mark.parametrize("name", ["paper", "hover", "step", "figure8", "waypoints"])
def test_every_trajectory_is_selectable_by_name(name):
    cfg = load_config(CONFIGS / "flight.yaml", [f"scenario.trajectory.name={name}"])
    s = make_trajectory(cfg.scenario.trajectory)
    r = s(3.0)
    assert all(math.isfinite(v) for v in r.pos_enu_m + r.vel_enu_m_s + r.acc_enu_m_s2)


def test_offset_moves_and_delays():
    s = offset(paper_helix(), (10.0, 0.0, -2.0), t0=1.0)
    assert s(3.0).pos_enu_m == pytest.approx(tuple(a + b for a, b in zip(paper_helix()(2.0).pos_enu_m, (10, 0, -2))))


def test_settle_time_and_total_variation():
    t = np.arange(10) * 0.1
    err = np.array([0.3, 0.2, 0.04, 0.06, 0.04, 0.01, 0.0, 0.0, 0.0, 0.0])
    assert settle_time(t, err, 0.05) == pytest.approx(0.4)
    assert settle_time(t, err, 1.0) == 0.0
    assert settle_time(t, np.full(10, 2.0), 0.05) is None
    x = np.array([[0.0], [1.0], [0.0], [1.0]])
    assert total_variation_rate(np.array([0.0, 1.0, 2.0, 3.0]), x) == pytest.approx([1.0])


def test_tracking_metrics_keys_and_windows():
    t = np.linspace(0, 5, 501)
    ref = np.zeros((501, 3))
    pos = np.zeros((501, 3))
    pos[t < 2.0, 0] = 1.0
    pos[t >= 2.0, 1] = 0.01
    m = tracking_metrics(t, pos, ref)
    assert set(METRIC_KEYS) <= set(m)
    assert m["pos_rms_3d_m"] == pytest.approx(0.01) and m["pos_max_3d_m"] == pytest.approx(0.01)
    assert m["settle_10cm_s"] == pytest.approx(2.0)
    assert "torque_tv_nm_s" in m["unavailable"] and not m["diverged"]
    pos[-1, 2] = 11.0
    assert tracking_metrics(t, pos, ref)["diverged"]
