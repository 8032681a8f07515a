"""Soak, bounded: no per-sample structure grows with the flight in either program, and what is
streamed to disk instead is what the in-memory records held.

The flights are the demo's (figure-8) in one process and in simulation time
(tests/inprocess_flight.py: the daemon's core and the SITL's server, no sockets). Memory is
measured as the number of blocks Python's allocator holds (``sys.getallocatedblocks``: every
live object), at equal phases of the streamed buffers, over N and 2N position samples of the
tracking phase: constant with the streamed records, growing by tens of blocks per sample
with the in-memory ones (the second flight shows the measurement catches that).
"""

from __future__ import annotations

import gc
import math
import random
import statistics
import sys

import numpy as np
import pytest

from offboard.daemon import DaemonCore, Phase, trace_row
from offboard.daemon_io import LatencyHistogram, LoopStats, _pct
from offboard.metrics import tracking_metrics
from offboard.metrics_stream import TrackingAccumulator
from offboard.records import (TRACK_CODE, FLIGHT_CODES, MAX_PLOT_POINTS, TraceWriter, col,
                              flight_rows_for_figures, ground_truth_metrics,
                              ground_truth_metrics_npz, telemetry_metrics,
                              telemetry_metrics_streamed, write_trace_csv)
from plant_sitl.truth import TruthRecorder
from tests.inprocess_flight import InProcessFlight, soak_config

N = 600                 # position samples (100 Hz): 6 s of tracking
WARMUP = 300


class _Stop(Exception):
    pass


def _blocks() -> int:
    gc.collect()
    return sys.getallocatedblocks()


def _fly_measuring(tmp_path, make_core, marks):
    """Fly; at the tracking-phase trace lengths in ``marks`` (multiples of the writer's
    chunk, so its buffer is empty there) record the allocated blocks; stop after the last."""
    cfg = soak_config(60.0)
    fl = InProcessFlight(cfg, make_core=make_core)
    fl.srv.truth = TruthRecorder(tmp_path / "truth.npz")
    got = {}
    t0 = [None]

    def on_step(f):
        core = f.core
        if core.phase is Phase.TRACK and t0[0] is None:
            t0[0] = core.trace_len
        if t0[0] is None:
            return
        k = core.trace_len - t0[0]
        for m in marks:
            if m not in got and k >= m:
                got[m] = _blocks()
                assert f.srv.truth._pending <= f.srv.truth.chunk
        if len(got) == len(marks):
            raise _Stop
    with pytest.raises(_Stop):
        fl.run(200.0, on_step=on_step)
    return fl, got


def test_daemon_and_sitl_memory_bounded_over_n_and_2n_samples(tmp_path):
    marks = (WARMUP, WARMUP + N, WARMUP + 2 * N)
    fl, b = _fly_measuring(tmp_path, lambda cfg: DaemonCore(cfg, trace_writer=TraceWriter(tmp_path / "trace.csv")),
                           marks)
    g1 = b[marks[1]] - b[marks[0]]
    g2 = b[marks[2]] - b[marks[1]]
    # streamed: no growth per sample (a few hundred blocks of noise: caches, log lines)
    assert abs(g1) < 1500 and abs(g2) < 1500, (g1, g2)
    assert fl.core.trace == [] and len(fl.core.trace_writer._buf) < fl.core.trace_writer.chunk_rows
    assert fl.srv.truth.n > 2 * N and fl.srv.truth._pending <= fl.srv.truth.chunk
    assert len(fl.core.log) < 100


class _Tee:
    """A trace writer that also keeps every entry (what the in-memory path kept)."""

    def __init__(self, path):
        self.w = TraceWriter(path)
        self.entries = []

    def add(self, e):
        self.entries.append(e)
        self.w.add(e)


class _TeeTruth(TruthRecorder):
    """A streaming recorder that also keeps the samples as the old server did (lists)."""

    def __init__(self, path):
        super().__init__(path, chunk=137)          # chunks that do not divide the count
        self.old = {k: [] for k in ("t_s", "time_boot_ms", "pos_ned_m", "vel_ned_m_s",
                                    "q_ned_frd", "armed", "nav_state")}

    def append(self, t_s, tb, pos, vel, q, armed, nav):
        super().append(t_s, tb, pos, vel, q, armed, nav)
        for k, v in zip(self.old, (t_s, tb, pos, vel, q, armed, nav)):
            self.old[k].append(v)


def test_streamed_records_equal_the_in_memory_ones(tmp_path):
    cfg = soak_config(12.0)
    tee = {}

    def make_core(c):
        tee["t"] = _Tee(tmp_path / "trace.csv")
        core = DaemonCore(c, trace_writer=tee["t"])
        return core
    fl = InProcessFlight(cfg, make_core=make_core)
    truth = _TeeTruth(tmp_path / "truth.npz")
    fl.srv.truth = truth
    blocks = []

    def on_step(f):
        if f.core.phase is Phase.TRACK and f.core.trace_len % 100 == 0 and len(blocks) < 2:
            if not blocks or f.core.trace_len >= blocks[0][0] + N:
                blocks.append((f.core.trace_len, _blocks()))
    assert fl.run(200.0, on_step=on_step) == 0
    core, t = fl.core, tee["t"]
    # the measurement of the first test sees the in-memory records grow
    assert len(blocks) == 2 and blocks[1][1] - blocks[0][1] > 10 * N, blocks
    t.w.close()
    # trace.csv, byte for byte, as the in-memory path wrote it
    tr = np.array([trace_row(e) for e in t.entries], dtype=float)
    write_trace_csv(tmp_path / "old.csv", tr)
    assert (tmp_path / "trace.csv").read_bytes() == (tmp_path / "old.csv").read_bytes()
    assert t.w.rows_written == len(tr) == core.trace_len
    # metrics from the streamed file (chunk by chunk) == those from the array
    old = telemetry_metrics(core, tr)
    new = telemetry_metrics_streamed(core, tmp_path / "trace.csv")
    _same_metrics(old, new)
    assert old["pos_rms_3d_m"] is not None and old["pos_rms_3d_m"] < 0.01
    # figure rows: the same thinned rows
    sel = np.isin(col(tr, "phase"), list(FLIGHT_CODES))
    fl_old = tr[sel]
    if len(fl_old) > MAX_PLOT_POINTS:
        fl_old = fl_old[::int(np.ceil(len(fl_old) / MAX_PLOT_POINTS))]
    import offboard.records as rec
    chunk = rec.READ_CHUNK_ROWS
    try:
        rec.READ_CHUNK_ROWS = 333                 # chunks that cut the flight rows anywhere
        assert len(next(rec.iter_trace_chunks(tmp_path / "trace.csv"))) == 333
        fl_new = flight_rows_for_figures(tmp_path / "trace.csv")
    finally:
        rec.READ_CHUNK_ROWS = chunk
    np.testing.assert_array_equal(fl_new, fl_old)
    # truth.npz: the arrays the old server's lists gave
    truth.close()
    o = truth.old
    want = {"t_s": np.asarray(o["t_s"], dtype=float),
            "time_boot_ms": np.asarray(o["time_boot_ms"], dtype=np.int64),
            "pos_ned_m": np.asarray(o["pos_ned_m"], dtype=float).reshape(-1, 3),
            "vel_ned_m_s": np.asarray(o["vel_ned_m_s"], dtype=float).reshape(-1, 3),
            "q_ned_frd": np.asarray(o["q_ned_frd"], dtype=float).reshape(-1, 4),
            "armed": np.asarray(o["armed"], dtype=bool),
            "nav_state": np.asarray(o["nav_state"], dtype=np.int64)}
    with np.load(tmp_path / "truth.npz") as z:
        assert sorted(z.files) == sorted(want)
        got = {k: z[k] for k in z.files}
    for k, v in want.items():
        assert got[k].dtype == v.dtype and got[k].shape == v.shape, k
        np.testing.assert_array_equal(got[k], v, err_msg=k)
    assert not (tmp_path / "truth.npz.parts").exists()
    # ground-truth metrics from the file chunk by chunk == from the arrays
    _same_metrics(ground_truth_metrics(core, want), ground_truth_metrics_npz(core, tmp_path / "truth.npz"))


def _same_metrics(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, float) and isinstance(y, float):
            assert math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-15), (k, x, y)
        elif isinstance(x, list) and x and isinstance(x[0], float):
            np.testing.assert_allclose(y, x, rtol=1e-12, atol=1e-15, err_msg=k)
        elif isinstance(x, dict):
            _same_metrics(x, y)
        else:
            assert x == y, (k, x, y)


def test_tracking_accumulator_equals_tracking_metrics_across_chunk_boundaries():
    rng = np.random.default_rng(3)
    n = 1000
    t = np.arange(n) * 0.01
    pos = rng.normal(0, 0.03, (n, 3))
    ref = np.zeros((n, 3))
    pos[499] = (0.2, 0, 0)         # the last sample outside the 10 cm band ends chunk 0..499
    pos[700:] *= 0.1               # inside 5 cm from here on (mostly)
    att, att_ref = rng.normal(0, 0.1, (n, 3)), rng.normal(0, 0.1, (n, 3))
    tilt = np.abs(rng.normal(0, 0.2, n))
    thrust = rng.normal(7, 0.3, n)
    nn = np.abs(rng.normal(0, 1, n))
    want = tracking_metrics(t, pos, ref, window_start_s=2.0, att=att, att_ref=att_ref, att_t=t,
                            tilt=tilt, ctrl_t=t, torque=None, thrust=thrust, rotor_sat=None,
                            nn_pos=nn, nn_att=None, sim_s=float(t[-1] - t[0]))
    for cuts in ([500], [137, 500, 501, 999], list(range(1, n))):
        acc = TrackingAccumulator(2.0, att=True, ctrl=True, tilt=True, nn=True)
        edges = [0, *cuts, n]
        for a, b in zip(edges, edges[1:]):
            acc.add(t[a:b], pos[a:b], ref[a:b], att=att[a:b], att_ref=att_ref[a:b],
                    tilt=tilt[a:b], thrust=thrust[a:b], nn_pos=nn[a:b])
        _same_metrics(want, acc.result(sim_s=float(t[-1] - t[0])))
    # never settling: the last sample is outside
    pos2 = pos.copy()
    pos2[-1] = (1.0, 0, 0)
    acc = TrackingAccumulator(2.0)
    acc.add(t[:999], pos2[:999], ref[:999])
    acc.add(t[999:], pos2[999:], ref[999:])
    r = acc.result()
    assert r["settle_5cm_s"] is None and r["settle_10cm_s"] is None
    assert r == tracking_metrics(t, pos2, ref, window_start_s=2.0) | {"sim_s": r["sim_s"]}


def test_latency_histogram_percentiles_match_the_sorted_values():
    rng = random.Random(5)
    for n in (1, 2, 7, 1000, 20000):
        vals = [rng.lognormvariate(math.log(3e-4), 0.6) for _ in range(n)]
        vals += [0.0, 0.015, 0.25][: max(0, min(3, n - 4))]      # zero, log bins, beyond
        h = LatencyHistogram()
        for v in vals:
            h.add(v)
        s = sorted(vals)
        for p in (0, 50, 99, 100):
            exact = _pct(s, p)
            tol = 0.05e-6 if exact < LatencyHistogram.LINEAR_MAX_S else exact * 1e-3
            assert abs(h.percentile(p) - exact) <= tol + 1e-15, (n, p, h.percentile(p), exact)
        assert h.max == max(vals) and h.min == min(vals) and h.n == len(vals)


def test_loop_stats_exact_counters():
    rng = random.Random(1)
    track = 7
    st = LoopStats(record_cpu=True, selections=(None, {track}))
    rows = []
    t = 0.0
    for i in range(30000):
        t += 0.01 + rng.uniform(-1e-3, 1e-3)
        ph = track if 5000 <= i < 25000 else 3
        lat = rng.lognormvariate(math.log(3e-4), 0.5)
        st.record(ph, lat, lat + 2e-5, t)
        rows.append((ph, lat, t))
    for sel, key in ((None, None), ({track}, {track})):
        pick = [(p, l, tt) for p, l, tt in rows if key is None or p in key]
        ts = [tt for _, _, tt in pick]
        per = [b - a for a, b in zip(ts, ts[1:])]
        s = st.summary(sel)
        assert s["setpoints"] == len(pick)
        assert s["achieved_rate_hz"] == pytest.approx((len(ts) - 1) / (ts[-1] - ts[0]), rel=1e-12)
        assert s["period_mean_ms"] == pytest.approx(statistics.fmean(per) * 1e3, rel=1e-9)
        assert s["period_jitter_ms"] == pytest.approx(statistics.pstdev(per) * 1e3, rel=1e-9)
        lat = sorted(l for _, l, _ in pick)
        assert abs(s["latency_p50_ms"] - _pct(lat, 50) * 1e3) <= 0.05e-3 + 1e-12
        assert abs(s["latency_p99_ms"] - _pct(lat, 99) * 1e3) <= 0.05e-3 + 1e-12
        assert s["latency_max_ms"] == lat[-1] * 1e3
    with pytest.raises(ValueError, match="no statistics for phases"):
        st.summary({1, 2})


def test_loop_stats_memory_constant():
    import tracemalloc
    st = LoopStats()
    st.record(TRACK_CODE, 1e-4, 2e-4, 0.0)
    tracemalloc.start()
    try:
        for i in range(1, 5001):
            st.record(TRACK_CODE, 1e-4 + i * 1e-9, 2e-4, i * 0.01)
        a = tracemalloc.get_traced_memory()[0]
        for i in range(5001, 15001):
            st.record(TRACK_CODE, 1e-4 + i * 1e-9, 2e-4, i * 0.01)
        b = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    assert b - a < 2000, (a, b)         # bytes: no per-sample storage
    assert st.summary({TRACK_CODE})["setpoints"] == 15001


def test_loop_stats_cpu_fraction_read_every_few_setpoints(monkeypatch):
    """The CPU fraction of a selection is its CPU time over its receipt span, from CPU
    readings taken at its first setpoint and every CPU_EVERY setpoints (not at every one)."""
    import offboard.daemon_io as dio
    clock = {"t": 0.0}
    reads = []

    class Times:                           # a process that uses 7 % of a core, 5 % as user
        def __init__(self, t):
            self.user, self.system = 0.05 * t, 0.02 * t

    def fake_times():
        reads.append(clock["t"])
        return Times(clock["t"])
    monkeypatch.setattr(dio.os, "times", fake_times)
    track = 7
    st = LoopStats(record_cpu=True, selections=(None, {track}))
    n = 3000
    for i in range(n):
        clock["t"] = t = 100.0 + i * 0.01
        st.record(track if i >= 1000 else 3, 3e-4, 3.2e-4, t)
    for sel in (None, {track}):
        s = st.summary(sel)
        assert s["cpu_frac_one_core"] == pytest.approx(0.07, rel=1e-9)
        assert s["cpu_user_frac_one_core"] == pytest.approx(0.05, rel=1e-9)
    assert len(reads) <= n // LoopStats.CPU_EVERY + 2      # the first of each selection
    assert 1000 * 0.01 + 100.0 in reads                    # the track selection's first
