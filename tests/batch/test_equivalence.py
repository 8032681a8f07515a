"""The batched simulator reproduces offline_sim.sim.run per member (flight.yaml: 1e-9 on
traces and metrics; paper.yaml: metrics within 1 %)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.config import default_config_path, load_config
from offboard.control.compile import numba_available
from offline_sim.batch import BatchSim, check_batchable, run_batch
from offline_sim.sim import run

# the kernel run by CPython always; compiled too where numba is installed (extra 'fast').
# Without numba the jit cases are reported as skipped, with the reason, not dropped
_NO_JIT = pytest.mark.skipif(not numba_available(),
                             reason="numba is not installed (pip install '.[fast]'): "
                                    "the compiled backend is not tested")
BACKENDS = ["python", pytest.param("jit", marks=_NO_JIT)]

FLIGHT = default_config_path("flight.yaml")
PAPER = default_config_path("paper.yaml")
SHORT = ["scenario.duration_s=3", "scenario.metrics_start_s=1.0"]

# every member differs from the others in what the Monte Carlo and the tuner vary
MEMBERS = [
    [],
    ["plant.mass_scale=1.3", "plant.inertia_scale=1.1"],
    ["position_controller.c1=[6.0, 6.0, 4.0]", "position_controller.eps=0.08",
     "attitude_controller.alpha=[10.0, 11.0, 12.0]", "attitude_controller.rbf.gamma=60.0"],
    ["scenario.disturbance.scale=5", "attitude_controller.eps=0.2", "position_controller.beta=0.7"],
    ["sim.link_delay_s=0.02", "plant.drag_scale=2.0"],
    ["sim.telemetry_delay_s=0.01", "scenario.disturbance.gusts.seed=7",
     "scenario.disturbance.gusts.std_m_s2=[0.3, 0.2, 0.1]", "position_controller.rbf.gamma=20.0"],
    ["scenario.initial.pos_m=[0.3, 0.6, 0.4]", "scenario.initial.euler_rad=[0.05, -0.05, 0.1]",
     "attitude_controller.c2=1.0", "sim.link_delay_s=0.007"],
]


def _flat(m: dict) -> dict:
    out = {}
    for k, v in m.items():
        if k == "wall_s":
            continue
        if isinstance(v, dict):
            out.update({f"{k}.{a}": b for a, b in v.items()})
        elif isinstance(v, list) and k != "unavailable":
            out.update({f"{k}[{i}]": b for i, b in enumerate(v)})
        else:
            out[k] = v
    return out


def _metric_diff(a: dict, b: dict) -> float:
    fa, fb = _flat(a), _flat(b)
    assert fa.keys() == fb.keys()
    worst = 0.0
    for k in fa:
        x, y = fa[k], fb[k]
        if isinstance(x, bool) or x is None or isinstance(x, (str, list)):
            assert x == y, k
        else:
            worst = max(worst, abs(x - y) / max(abs(x), 1e-12))
    return worst


@pytest.fixture(scope="module")
def singles():
    return [run(load_config(FLIGHT, SHORT + m)) for m in MEMBERS]


@pytest.fixture(scope="module", params=BACKENDS)
def flight_runs(request, singles):
    cfgs = [load_config(FLIGHT, SHORT + m) for m in MEMBERS]
    traced = run_batch(cfgs, record="trace", backend=request.param)
    streamed = run_batch(cfgs, record="metrics", backend=request.param)
    return singles, traced, streamed


def test_flight_traces_match_single_runs(flight_runs):
    singles, traced, _ = flight_runs
    worst = 0.0
    for s, b in zip(singles, traced):
        assert set(s.trace) == set(b.trace)
        for key, a in s.trace.items():
            c = b.trace[key]
            assert a.shape == c.shape, key
            if a.dtype == bool:
                assert np.array_equal(a, c), key
            elif a.size:
                worst = max(worst, float(np.max(np.abs(a - c))))
    assert worst <= 1e-9, worst


def test_flight_metrics_match_single_runs(flight_runs):
    singles, traced, streamed = flight_runs
    for s, b, m in zip(singles, traced, streamed):
        assert not s.metrics["diverged"]
        assert _metric_diff(s.metrics, b.metrics) <= 1e-9
        assert _metric_diff(s.metrics, m.metrics) <= 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_paper_metrics_within_one_percent(backend):
    members = [[], ["plant.mass_scale=1.2", "scenario.disturbance.scale=2"]]
    cfgs = [load_config(PAPER, ["scenario.duration_s=3", "scenario.metrics_start_s=1.5"] + m) for m in members]
    for s, b in zip((run(c) for c in cfgs), run_batch(cfgs, backend=backend)):
        fs, fb = _flat(s.metrics), _flat(b.metrics)
        for k in ("pos_rms_3d_m", "pos_max_3d_m", "tilt_max_rad", "att_rms_rad[0]", "torque_tv_nm_s[0]",
                  "nn_out_max.position", "nn_out_max.attitude"):
            x, y = fs[k], fb[k]
            assert abs(x - y) <= 0.01 * abs(x) + 1e-12, (k, x, y)
        assert s.metrics["diverged"] == b.metrics["diverged"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_diverging_member_is_flagged_and_does_not_disturb_the_others(backend):
    cfgs = [load_config(FLIGHT, SHORT + m) for m in ([], ["scenario.disturbance.scale=400"])]
    single = [run(c) for c in cfgs]
    assert single[1].metrics["diverged"] and not single[0].metrics["diverged"]
    res = run_batch(cfgs, backend=backend)
    assert res[1].metrics["diverged"]
    assert not res[0].metrics["diverged"]
    assert _metric_diff(single[0].metrics, res[0].metrics) <= 1e-9


def test_structural_differences_are_refused_with_the_key():
    a = load_config(FLIGHT, SHORT)
    b = load_config(FLIGHT, SHORT + ["attitude_controller.switching=tanh"])
    with pytest.raises(ValueError, match="attitude_controller.switching"):
        check_batchable([a, b])
    with pytest.raises(ValueError, match="ann-tsmc"):
        BatchSim([a], controller="px4-cascade")


@_NO_JIT
def test_backends_agree_bit_for_bit():
    cfgs = [load_config(FLIGHT, SHORT + m) for m in MEMBERS[:3]]
    ref = run_batch(cfgs, record="metrics", backend="python")
    for be in ("jit",):
        for a, b in zip(ref, run_batch(cfgs, record="metrics", backend=be)):
            assert {k: v for k, v in a.metrics.items() if k != "wall_s"} == \
                   {k: v for k, v in b.metrics.items() if k != "wall_s"}
