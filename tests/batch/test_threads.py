"""The batch's members are stepped on threads (the compiled kernel releases the GIL): the
results must not depend on the thread count, and a bad count is a clear error."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.cli import main
from offboard.config import default_config_path, load_config
from offboard.control.compile import numba_available
from offline_sim.batch import BatchSim, default_threads, local_plan, run_batch, run_many

from .test_equivalence import MEMBERS, SHORT

_NO_JIT = pytest.mark.skipif(not numba_available(),
                             reason="numba is not installed (pip install '.[fast]'): "
                                    "the compiled backend is not tested")
FLIGHT = default_config_path("flight.yaml")


def _cfgs(members=MEMBERS):
    # the equivalence members (gusts, delays, gains, a large disturbance) plus a diverging one
    return [load_config(FLIGHT, SHORT + m) for m in members] + \
        [load_config(FLIGHT, SHORT + ["scenario.disturbance.scale=400"])]


def _same(a, b):
    for x, y in zip(a, b):
        assert {k: v for k, v in x.metrics.items() if k != "wall_s"} == \
               {k: v for k, v in y.metrics.items() if k != "wall_s"}
        if x.trace is not None:
            assert set(x.trace) == set(y.trace)
            for key in x.trace:
                assert np.array_equal(x.trace[key], y.trace[key], equal_nan=True), key


@pytest.mark.parametrize("backend", ["python", pytest.param("jit", marks=_NO_JIT)])
@pytest.mark.parametrize("record", ["metrics", "trace"])
def test_thread_count_does_not_change_results(backend, record):
    cfgs = _cfgs() if backend == "jit" else _cfgs(MEMBERS[4:6])
    ref = BatchSim(cfgs).run(record, backend, threads=1)
    assert ref[-1].metrics["diverged"] and not ref[0].metrics["diverged"]
    for threads in (2, 3, len(cfgs) + 5):       # more threads than members: one each
        bs = BatchSim(cfgs)
        out = bs.run(record, backend, threads=threads)
        assert bs.threads == min(threads, len(cfgs))
        _same(ref, out)


@_NO_JIT
def test_run_many_processes_and_threads_agree():
    cfgs = _cfgs(MEMBERS[:4])
    ref = [r.metrics for r in run_batch(cfgs)]
    for kw in ({}, {"workers": 1, "threads": 1}, {"workers": 2}, {"workers": 2, "threads": 2},
               {"threads": 3}):
        got = run_many(cfgs, **kw)
        assert [{k: v for k, v in m.items() if k != "wall_s"} for m in got] == \
               [{k: v for k, v in m.items() if k != "wall_s"} for m in ref], kw


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True])
def test_bad_thread_count_is_a_clear_error(bad):
    cfgs = _cfgs(MEMBERS[:1])
    with pytest.raises(ValueError, match=r"threads must be an integer >= 1 \(got "):
        BatchSim(cfgs).run("metrics", threads=bad)
    with pytest.raises(ValueError, match=r"threads must be an integer >= 1 \(got "):
        run_many(cfgs, threads=bad)


def test_bad_worker_count_is_a_clear_error():
    with pytest.raises(ValueError, match=r"workers must be an integer >= 1, or 0 for the default \(got -2\)"):
        local_plan(-2)
    assert local_plan(0) == local_plan(None) == (1, None)
    assert local_plan(2, 3) == (2, 3)


def test_default_threads_share_the_cores(monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 8)
    assert default_threads("jit") == 8
    assert default_threads("jit", 3) == 2          # processes x threads <= cores
    assert default_threads("jit", 16) == 1
    assert default_threads("python") == 1          # CPython holds the GIL


@pytest.mark.parametrize("cmd", [["montecarlo", "--n", "2"], ["bench", "batch", "--batch", "2"],
                                 ["tune", "--budget", "2", "--mc-n", "1"]])
@pytest.mark.parametrize("value", ["0", "-3", "two"])
def test_threads_option_refuses_a_bad_count(cmd, value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(cmd + ["--threads", value])
    assert exc.value.code == 2
    assert f"--threads: must be an integer >= 1 (got '{value}')" in capsys.readouterr().err


def test_montecarlo_threads_option_reported_and_results_unchanged(tmp_path):
    import json
    args = ["montecarlo", "--config", str(FLIGHT), "--n", "3", "--seed", "4", "--no-plots",
            "--set", "scenario.duration_s=2", "--set", "scenario.metrics_start_s=1.0"]
    runs = {}
    for t in ("1", "2"):
        assert main(args + ["--threads", t, "--out", str(tmp_path / t)]) == 0
        runs[t] = json.loads((tmp_path / t / "summary.json").read_text())
        assert runs[t]["threads"] == int(t) and runs[t]["workers"] == 1
    assert runs["1"]["members"] == runs["2"]["members"]


@_NO_JIT
def test_runs_over_several_chunks_match_single_runs_on_any_thread_count():
    # 9 s = 9000 plant steps: three kernel chunks of 4096 steps (the gust samples' pieces).
    # Streaming, a member without gusts runs all its steps in one call, a gust member chunk by
    # chunk; traced, every member chunk by chunk: all must give sim.run's metrics
    from offline_sim.sim import run
    from .test_equivalence import _metric_diff
    long = ["scenario.duration_s=9", "scenario.metrics_start_s=2.0"]
    members = [[], MEMBERS[5], ["sim.link_delay_s=0.02", "sim.telemetry_delay_s=0.01",
                                "scenario.disturbance.scale=3"]]
    cfgs = [load_config(FLIGHT, long + m) for m in members]
    singles = [run(c) for c in cfgs]
    for threads in (1, 2):
        streamed = BatchSim(cfgs).run("metrics", threads=threads)
        traced = BatchSim(cfgs).run("trace", threads=threads)
        for s, a, b in zip(singles, streamed, traced):
            assert not s.metrics["diverged"]
            assert _metric_diff(s.metrics, a.metrics) <= 1e-9
            assert _metric_diff(s.metrics, b.metrics) <= 1e-9
            assert np.max(np.abs(s.trace["state"] - b.trace["state"])) <= 1e-9
