"""Closed-loop bars of the flight-core issue, pinned (in-process, simulation time only)."""
import math

import numpy as np
import pytest

from offboard.metrics import METRIC_KEYS
from tests.conftest import sim_metrics

FROZEN = ("position_controller.rbf.gamma=0", "attitude_controller.rbf.gamma=0")


def test_paper_yaml_reproduces_the_paper():
    m = sim_metrics("paper.yaml").metrics
    assert not m["diverged"]
    assert m["pos_rms_3d_m"] <= 0.025
    assert m["pos_max_3d_m"] <= 0.04
    assert m["settle_10cm_s"] <= 2.0
    assert m["settle_5cm_s"] <= 2.3
    assert set(METRIC_KEYS) <= set(m)


def test_paper_networks_contribute_nothing():
    """ERRATA: with the printed raw inputs every Gaussian of the printed networks is (near)
    zero on this trajectory, so the ANN terms vanish and the loops run on c1 s + c2 sign(s)."""
    m = sim_metrics("paper.yaml").metrics
    nn = m["nn_out_max"]
    assert nn["position"] < 1e-6 and nn["attitude"] < 1e-6
    # ... and it really is the same as the model-free TSMC with W = 0
    frozen = sim_metrics("paper.yaml", FROZEN).metrics
    assert frozen["pos_rms_3d_m"] == pytest.approx(m["pos_rms_3d_m"], rel=1e-3)


def test_paper_attitude_limit_cycles_as_errata_predicts():
    """sign() at 1 kHz: the attitude loop chatters in a limit cycle (reported, not hidden)."""
    m = sim_metrics("paper.yaml").metrics
    assert min(m["att_rms_rad"]) > 0.05
    flight = sim_metrics("flight.yaml").metrics
    assert min(m["att_rms_rad"]) > 10 * max(flight["att_rms_rad"])


def test_flight_yaml_bars():
    m = sim_metrics("flight.yaml").metrics
    assert not m["diverged"]
    assert m["pos_rms_3d_m"] <= 0.003
    assert max(m["att_rms_rad"]) <= 0.02
    assert max(m["torque_tv_nm_s"][:2]) <= 40.0
    assert m["saturation_frac"] <= 0.01
    # in flight.yaml the networks do contribute
    assert m["nn_out_max"]["position"] > 1e-3 and m["nn_out_max"]["attitude"] > 1e-3


def test_flight_beats_the_px4_cascade_5x():
    ann = sim_metrics("flight.yaml").metrics["pos_rms_3d_m"]
    px4 = sim_metrics("flight.yaml", (), "px4-cascade").metrics
    assert not px4["diverged"]
    assert ann * 5 <= px4["pos_rms_3d_m"]


@pytest.mark.parametrize("override", ["plant.mass_scale=1.3", "plant.inertia_scale=1.3",
                                      "scenario.disturbance.scale=5", "sim.link_delay_s=0.02"])
def test_flight_robustness(override):
    m = sim_metrics("flight.yaml", (override,)).metrics
    assert not m["diverged"]
    assert m["pos_rms_3d_m"] <= 0.02
    assert m["tilt_max_rad"] <= 0.6


def test_networks_earn_their_place():
    on = sim_metrics("flight.yaml", ("plant.mass_scale=1.3",)).metrics["pos_rms_3d_m"]
    off = sim_metrics("flight.yaml", ("plant.mass_scale=1.3",) + FROZEN).metrics["pos_rms_3d_m"]
    assert on <= 0.7 * off


def test_trace_is_consistent():
    r = sim_metrics("flight.yaml")
    tr = r.trace
    n = len(tr["t"])
    assert tr["state"].shape == (n, 12) and tr["pos_ref"].shape == (n, 3)
    assert np.all(np.diff(tr["t"]) > 0)
    assert np.all(np.isfinite(tr["state"]))
    # the weight norms respect the configured projection bounds
    assert tr["pos_w_norm"].max() <= 3.0 * (1 + 1e-9)
    assert tr["att_w_norm"].max() <= 5.0 * (1 + 1e-9)


def test_simulation_is_deterministic():
    from offboard.config import load_config
    from offline_sim.sim import run
    from tests.conftest import CONFIGS
    cfg = load_config(CONFIGS / "flight.yaml", ["scenario.duration_s=3"])
    a, b = run(cfg), run(cfg)
    assert np.array_equal(a.trace["state"], b.trace["state"])


def test_a_diverging_run_is_reported_not_raised():
    """The model-based TSMC with the paper's sign() and 1 kHz loops diverges (chattering fed
    through the reference feed-forward): the run ends early and says so."""
    r = sim_metrics("paper.yaml", (), "mb-tsmc")
    assert r.metrics["diverged"] is True
    assert r.metrics["sim_s"] < 20.0
    assert r.metrics["pos_rms_3d_m"] is None or r.metrics["pos_rms_3d_m"] > 0.02
