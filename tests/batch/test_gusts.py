"""The gusts' recursion is one function (plant_sitl.disturbance.gauss_markov): CPython runs it
on lists for the single-vehicle loop, the batch runs it compiled on arrays; same bits."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.config import default_config_path, load_config
from offboard.control.compile import jit_disabled, numba_available
from offline_sim import kernel as kernel_mod
from offline_sim.batch import BatchSim
from plant_sitl.disturbance import Disturbance, gauss_markov

FLIGHT = default_config_path("flight.yaml")
GUSTS = ["scenario.disturbance.gusts.std_m_s2=[0.3, 0.2, 0.1]", "scenario.disturbance.gusts.seed=11",
         "scenario.disturbance.gusts.tau_s=0.3"]


@pytest.mark.skipif(not numba_available() or jit_disabled(), reason="numba is not installed or disabled")
def test_compiled_recursion_gives_the_python_gusts():
    cfg = load_config(FLIGHT, GUSTS)
    rec = kernel_mod.gusts()
    assert rec is not gauss_markov and rec.py_func is gauss_markov
    py = Disturbance(cfg.scenario.disturbance, 0.001)
    jit = Disturbance(cfg.scenario.disturbance, 0.001, rec)
    n = Disturbance._CHUNK
    for k0 in (0, n, 2 * n, 3 * n):            # four chunks: the state carries over
        a, b = py.gust_rows(k0, n), jit.gust_rows(k0, n)
        assert a.shape == b.shape == (n, 3)
        assert np.array_equal(a, b)
        assert [py.at_gust(k0 + i) for i in (0, 7, n - 1)] == [jit.at_gust(k0 + i) for i in (0, 7, n - 1)]
    with pytest.raises(ValueError, match="forward only"):
        jit.gust_rows(0, 10)


def test_recursion_on_lists_and_arrays():
    w = np.random.default_rng(3).standard_normal((50, 3))
    g_list, g_arr = [0.1, -0.2, 0.3], np.array([0.1, -0.2, 0.3])
    out_list, out_arr = [[0.0] * 3 for _ in range(50)], np.empty((50, 3))
    gauss_markov(0.99, g_list, w.tolist(), out_list)
    gauss_markov(0.99, g_arr, w, out_arr)
    assert np.array_equal(np.array(out_list), out_arr)
    assert g_list == out_list[-1] == g_arr.tolist()
    assert out_arr[0, 1] == 0.99 * -0.2 + w[0, 1]


@pytest.mark.parametrize("backend", ["python", pytest.param("jit", marks=pytest.mark.skipif(
    not numba_available(), reason="numba is not installed"))])
def test_a_batch_with_gusts_runs_twice_with_the_same_result(backend):
    # 5 s = 5000 steps, two gust chunks: a second run draws the gusts afresh from step 0
    cfgs = [load_config(FLIGHT, ["scenario.duration_s=5", "scenario.metrics_start_s=1.0"] + GUSTS)]
    bs = BatchSim(cfgs)
    first = bs.run("metrics", backend)[0].metrics
    second = bs.run("metrics", backend)[0].metrics
    assert {k: v for k, v in first.items() if k != "wall_s"} == \
           {k: v for k, v in second.items() if k != "wall_s"}
