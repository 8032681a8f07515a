"""The closed loop of :mod:`offline_sim.sim` for a batch of B vehicles.

``run_batch(cfgs)`` simulates every configuration of ``cfgs`` (ann-tsmc in both loops) and
returns, per member, what ``offline_sim.sim.run(cfg)`` returns for it: the same metrics and,
with ``record="trace"``, the same trace arrays, bit for bit on the configurations tested
(flight.yaml and paper.yaml). Bit-exactness matters: with beta < 1 the terminal surface
|e|^beta amplifies a last-bit difference to 1e-6 within seconds. It holds because every
member is stepped by :func:`offline_sim.kernel.member_chunk`, which calls the same law
functions as sim.py (offboard.control, plant_sitl.dynamics), compiled by numba without
fast-math (backend 'jit', extra ``fast``) or run by CPython (backend 'python': exact, slow).

Every numerically relevant value may differ between members: plant truth (mass, inertia,
drag, scales, rotor limits), what the controller believes (vehicle), both laws' gains,
boundary layers, RBF parameters (width, centres, input scales, gamma, leakage, bound,
freeze_when_saturated), torque/thrust/tilt limits, command filter, initial state, disturbance
(scale, sinusoid, wind, gusts with their own seed) and the link and telemetry delays. What
fixes the loop's structure must be shared (loop and plant rates, duration, metric window,
trajectory, switching-function kind, RBF node count and input kind); :func:`check_batchable`
names the first key that differs, and :func:`run_many` groups members by structure.

Divergence is checked as in sim.py (every 10 ms: position error > 10 m, tilt > 90 deg or a
non-finite state); a diverged member's trace ends there, and it is parked (reset) so that
it cannot slow the others down. When a single-vehicle run hits a Python floating-point
exception between two checks (math.sin(inf)), its trace ends a few steps earlier than the
batch's; the ``diverged`` flag agrees, the other metrics of such members may not.

``wall_s`` of a batch member is the batch loop's wall time divided by B. The members are
stepped on threads (``run(threads=...)``, default one per core with the compiled kernel,
which releases the GIL); each member is independent, so the thread count changes no bit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from offboard.control.attitude import AttitudeTsmc
from offboard.control.compile import for_kernel, jit_disabled, numba_available
from offboard.control.position import PositionTsmc
from offboard.metrics import METRIC_KEYS, _f, _list
from offboard.trajectory import make_trajectory, sample_table

from plant_sitl.disturbance import Disturbance, gauss_markov
from plant_sitl.dynamics import mixer_geometry, plant_constants, plant_params

from . import kernel as kernel_mod
from .results import _metrics, initial_state, loop_timing, trace_dict

_CHUNK = Disturbance._CHUNK      # one chunk of gust samples per kernel call
# sim.py layout [pos, vel, euler, rate] <- internal [pos, euler, vel, rate]

# keys that may differ between the members of one batch (prefix match on dotted keys)
PER_MEMBER_PREFIXES = (
    "vehicle.", "plant.", "scenario.initial.", "scenario.disturbance.",
    "sim.link_delay_s", "sim.telemetry_delay_s",
    "baselines.", "sitl.", "safety.", "daemon.", "montecarlo.",      # not read by the loop
)
_LAW_PER_MEMBER = ("alpha", "beta", "c1", "c2", "eps", "e_min", "literal_signs", "tilt_max_rad",
                   "thrust_min_n", "thrust_max_n", "thrust_xy_margin_n", "command_filter_rad_s",
                   "torque_max_nm", "rbf.width", "rbf.centre_range", "rbf.input_scale",
                   "rbf.gamma", "rbf.leakage", "rbf.e_modification", "rbf.weight_bound",
                   "rbf.freeze_when_saturated")
PER_MEMBER_PREFIXES += tuple(f"{loop}.{k}" for loop in ("position_controller", "attitude_controller")
                             for k in _LAW_PER_MEMBER)


@functools.lru_cache(maxsize=4096)
def _per_member(key: str) -> bool:
    return any(key == p or key.startswith(p if p.endswith(".") else p + ".") or key == p.rstrip(".")
               for p in PER_MEMBER_PREFIXES)


def _structural(obj, prefix: str = ""):
    """(dotted key, value) of the fields of config ``obj`` that are not per member; a section
    that is per member as a whole (``sitl``, ``daemon``, ...) is not walked."""
    for f in dataclasses.fields(obj):
        key = prefix + f.name
        if _per_member(key):
            continue
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            yield from _structural(v, key + ".")
        else:
            yield key, v


def check_batchable(cfgs: Sequence) -> None:
    """Raise ValueError naming the first structural key on which the members differ."""
    if not cfgs:
        raise ValueError("empty batch")
    ref = dict(_structural(cfgs[0]))
    for i, c in enumerate(cfgs[1:], 1):
        flat = dict(_structural(c))
        if flat != ref:
            for k in sorted(set(ref) | set(flat)):
                if ref.get(k) != flat.get(k):
                    raise ValueError(f"batch member {i} differs from member 0 in {k} "
                                     f"({flat.get(k)!r} vs {ref.get(k)!r}): only per-member "
                                     f"values may differ within one batch")


def structure_key(cfg) -> tuple:
    """Members with equal keys can share one batch."""
    return tuple(sorted((k, repr(v)) for k, v in _structural(cfg)))


@dataclass
class BatchResult:
    """One member's result, shaped like sim.SimResult (``trace`` is None unless recorded)."""
    controller: str
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] | None = None


class BatchSim:
    """The closed loop for B structurally identical configurations (see the module doc)."""

    def __init__(self, cfgs: Sequence, controller: str = "ann-tsmc", checked: bool = False):
        if controller != "ann-tsmc":
            raise ValueError(f"the batched simulator implements ann-tsmc only (got {controller!r}); "
                             f"use offline_sim.sim.run for the other controllers")
        cfgs = list(cfgs)
        if any(c.attitude_controller.law != "tsmc" for c in cfgs):
            raise ValueError("the batched simulator implements the sliding-mode attitude law "
                             "only (attitude_controller.law px4): use offline_sim.sim.run")
        if not checked:          # run_many has grouped them by structure_key already
            check_batchable(cfgs)
        self.cfgs = cfgs
        self.controller = controller
        c0 = cfgs[0]
        self.B = len(cfgs)
        # the timing is structure (shared), but for the delays (per member)
        timing = [loop_timing(c) for c in cfgs]
        t0 = timing[0]
        self.dt, self.n, self.pos_every, self.att_every = t0.dt, t0.n, t0.pos_every, t0.att_every
        self.dt_pos, self.dt_att, self.check_every = t0.dt_pos, t0.dt_att, t0.check_every
        self.n_link = [t.n_link for t in timing]
        self.n_tel = [t.n_tel for t in timing]
        self.traj = make_trajectory(c0.scenario.trajectory)
        self.window_start_s = c0.scenario.metrics_start_s

        # per member: the laws' own gains, the plant constants and the mixer geometry, in the
        # types the kernel is compiled for (offboard.control.compile.for_kernel)
        Ps = [plant_params(c.plant) for c in cfgs]
        self.plant_c = [plant_constants(P) for P in Ps]
        self.geo = [for_kernel(mixer_geometry(P)) for P in Ps]
        pls = [PositionTsmc(c.position_controller, c.vehicle, "ann") for c in cfgs]
        als = [AttitudeTsmc(c.attitude_controller, c.plant, "ann") for c in cfgs]
        self.p_gains = [for_kernel(l.gains) for l in pls]
        self.a_gains = [for_kernel(l.gains) for l in als]
        self.f_m = [l.filter.matrix(self.dt_att) for l in als]
        self.p_nodes, self.p_nin = pls[0].rbf.nodes, pls[0].rbf.n_inputs
        self.a_nodes, self.a_nin = als[0].rbf.nodes, als[0].rbf.n_inputs
        self.hover_thrust = [float(c.vehicle.mass_kg * c.vehicle.gravity_m_s2) for c in cfgs]

        # initial state, internal layout
        self.X0 = np.array([initial_state(c) for c in cfgs], dtype=float)     # (B, 12), sim.py's
        self._dist_setup(cfgs)

    # ---------------------------------------------------------------- disturbances
    def _dist_setup(self, cfgs) -> None:
        """Per member: the disturbance's constants DM (active, scale, wind x3, position and
        attitude amplitudes x3) and its two rows of the sine tables (as Disturbance.table)."""
        t = np.arange(self.n) * self.dt
        dists = [Disturbance(c.scenario.disturbance, self.dt) for c in cfgs]
        self.DM = np.zeros((self.B, 11))
        self.sin_rows = np.zeros((self.B, 2), dtype=int)
        rows: dict[float, int] = {}
        tabs = []
        for b, d in enumerate(dists):
            s = d.sin
            for j, f in enumerate((s.pos_freq_rad_s, s.att_freq_rad_s) if s else (0.0, 0.0)):
                if f not in rows:
                    rows[f] = len(tabs)
                    tabs.append(np.sin(f * t))
                self.sin_rows[b, j] = rows[f]
            amp = tuple(s.pos_amp_m_s2) + tuple(s.att_amp_rad_s2) if s else (0.0,) * 6
            self.DM[b] = (float(d.active), d.scale) + d.wind + amp
        self.sin_tab = np.stack(tabs)

    # ---------------------------------------------------------------- loop
    def run(self, record: str = "metrics", backend: str = "auto",
            threads: int | None = None) -> list[BatchResult]:
        """Simulate; ``record`` is 'metrics' (streaming, any B) or 'trace' (full traces).

        ``backend``: 'jit' (the kernel compiled by numba), 'python' (the same kernel run by
        CPython per member: exact, slow) or 'auto' (environment variable
        PLANT_SITL_BATCH_BACKEND, else jit when numba is installed). Both give the same bits.
        ``threads``: threads stepping the members (default: :func:`default_threads`, at most B);
        the compiled kernel releases the GIL, and every member is independent, so the results do
        not depend on it.
        """
        if record not in ("metrics", "trace"):
            raise ValueError("record must be 'metrics' or 'trace'")
        self.backend = resolve_backend(backend)
        self.threads = min(check_threads(threads) if threads is not None
                           else default_threads(self.backend), self.B)
        return self._run(record)

    def _run(self, record: str) -> list[BatchResult]:
        f = kernel_mod.chunk() if self.backend == "jit" else kernel_mod.member_chunk
        B, n, dt = self.B, self.n, self.dt
        traj = self.traj
        sink = _TraceSink(self) if record == "trace" else _MetricsSink(self)
        X = self.X0.copy()
        XF = np.empty((B, 12))
        flags = np.full((B, 2), (1, n), dtype=np.int64)      # alive, k_end
        Wp = np.zeros((B, 3, self.p_nodes))
        Wa = np.zeros((B, 3, self.a_nodes))
        F = np.zeros((B, 6))
        U = np.zeros((B, 5))
        R = max(self.n_link) // self.pos_every + 2
        CB = np.zeros((B, R, 5))
        L = max(self.n_tel) + 1
        H = np.zeros((B, L, 12))
        T = self.threads
        # the laws' scratch arrays (input vector z, node activations phi), one set per thread
        works = [(np.empty(self.p_nin), np.empty(self.p_nodes), np.empty(self.a_nin),
                  np.empty(self.a_nodes)) for _ in range(T)]
        pe, ae, ce = self.pos_every, self.att_every, self.check_every
        hover_yaw = float(traj(0.0).yaw_rad)
        # wall_s counts the trajectory tables: sim.run samples the trajectory inside its loop
        t0 = time.perf_counter()
        # trajectory tables: position-loop samples traj(k dt), check samples traj(k dt + dt)
        REFP = np.ascontiguousarray(sample_table(traj, np.arange(n // pe + 2) * pe * dt))
        REFC = np.ascontiguousarray(sample_table(traj, np.arange(n // ce + 2) * ce * dt + dt)[:, 0:3])
        DM, SINT, srow = self.DM, self.sin_tab, self.sin_rows
        stream = record == "metrics"
        MA = np.zeros((B, 27))
        MA[:, 4] = MA[:, 7] = MA[:, 25] = MA[:, 26] = -np.inf
        MA[:, 5] = MA[:, 6] = -1.0
        REFALL = sink.ref if stream else np.zeros((1, 3))
        no_gust = np.zeros((0, 3))
        # each run draws its gusts afresh, with the recursion compiled like the kernel
        has = [c.scenario.disturbance.gusts is not None for c in self.cfgs]
        rec = kernel_mod.gusts() if self.backend == "jit" and any(has) else gauss_markov
        gusts = [Disturbance(c.scenario.disturbance, dt, rec) if h else None
                 for c, h in zip(self.cfgs, has)]
        start_s = float(self.window_start_s)

        def step(members, work, chunks, SCm, PRm, ARm, WRm):
            """Every chunk (k0, k1, kp0, ka0, kc0) of ``chunks``, in order, for each member b
            taken from the iterator ``members``; ``work``: this task's scratch arrays of the laws.
            Streaming, a member without gusts runs all its steps in one call."""
            zp, phip, za, phia = work
            for b in members:
                dist = gusts[b]
                for k0, k1, kp0, ka0, kc0 in (whole if stream and dist is None else chunks):
                    gust = no_gust if dist is None else dist.gust_rows(k0, k1 - k0)
                    f(k0, k1, dt, self.dt_pos, self.dt_att, pe, ae, ce, self.p_gains[b],
                      self.a_gains[b], self.f_m[b], self.plant_c[b], self.geo[b], self.n_link[b],
                      self.n_tel[b], self.hover_thrust[b], hover_yaw, DM[b], SINT[srow[b, 0]],
                      SINT[srow[b, 1]], gust, X[b], self.X0[b], Wp[b], Wa[b], F[b], U[b], CB[b],
                      H[b], flags[b], XF[b], REFP, REFC, SCm[b], PRm[b], ARm[b], WRm[b], kp0,
                      ka0, kc0, stream, MA[b], REFALL, start_s, zp, phip, za, phia)

        def run(chunks, bufs):
            """``chunks`` for every member: on this thread, or on T threads that each take the
            next member when done with one (next() of a range iterator is atomic under the GIL;
            the members are independent, so the order changes no result)."""
            members = iter(range(B))
            if pool is None:
                step(members, works[0], chunks, *bufs)
                return
            for fut in [pool.submit(step, members, works[t], chunks, *bufs) for t in range(T)]:
                fut.result()

        # chunks of _CHUNK steps (a member's gust samples come in those pieces)
        bounds = [(k0, min(n, k0 + _CHUNK), -(-k0 // pe) * pe, -(-k0 // ae) * ae, -(-k0 // ce) * ce)
                  for k0 in range(0, n, _CHUNK)]
        whole = [(0, n, 0, 0, 0)]
        pool = ThreadPoolExecutor(T, thread_name_prefix="batch") if T > 1 else None
        try:
            if stream:        # nothing is collected between chunks: each member runs them all
                run(bounds, [np.empty((B, 1, w)) for w in (12, 11, 14, 2)])
            else:
                for k0, k1, kp0, ka0, kc0 in bounds:
                    PK = np.arange(kp0, k1, pe)
                    AK = np.arange(ka0, k1, ae)
                    WK = np.arange(kc0, k1, ce)
                    C = k1 - k0
                    bufs = [np.empty((B, r, w)) for r, w in zip((C, len(PK), len(AK), len(WK)),
                                                                (12, 11, 14, 2))]
                    run([(k0, k1, kp0, ka0, kc0)], bufs)
                    SCm, PRm, ARm, WRm = bufs
                    sink.states[:C] = SCm.transpose(1, 2, 0)
                    sink.blocks(PK, PRm.transpose(1, 2, 0), AK, ARm.transpose(1, 2, 0), WK,
                                WRm.transpose(1, 2, 0))
                    sink.end_chunk(k0, k1, flags[:, 1])
        finally:
            if pool is not None:
                pool.shutdown()
        self.wall_s = wall = time.perf_counter() - t0
        alive = flags[:, 0] != 0
        XF[alive] = X[alive]
        XF = XF.T.copy()
        k_end = flags[:, 1].copy()
        sink.ma = MA.T.copy()
        return sink.finish(XF, k_end, ~alive, wall)


_SAID = {"python": False}
BACKENDS = ("auto", "python", "jit")


def check_threads(threads) -> int:
    """``threads`` if it is an integer >= 1, else a ValueError naming the value."""
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1 (got {threads!r})")
    return int(threads)


def default_threads(backend: str = "jit", processes: int = 1) -> int:
    """Threads for a batch in each of ``processes`` processes: the compiled kernel releases the
    GIL, so its share of the cores (at least 1); 1 for the python backend (CPython holds the
    GIL: threads would only add switching)."""
    return max(1, (os.cpu_count() or 1) // processes) if backend == "jit" else 1


def resolve_backend(backend: str = "auto") -> str:
    """'jit' or 'python' for a batch backend choice (auto: PLANT_SITL_BATCH_BACKEND, else jit
    when numba is installed). Without numba, auto says once that the fast extra makes it fast."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)} (got {backend!r})")
    if backend == "auto":
        backend = os.environ.get("PLANT_SITL_BATCH_BACKEND", "auto")
        if backend == "numpy":
            raise ValueError("PLANT_SITL_BATCH_BACKEND=numpy is gone: the batch runs the laws' one "
                             "source, compiled (jit) or by CPython per member (python); set "
                             "PLANT_SITL_BATCH_BACKEND=python")
        if backend not in BACKENDS:
            raise ValueError(f"PLANT_SITL_BATCH_BACKEND must be auto, python or jit (got {backend!r})")
    fast = numba_available() and not jit_disabled()
    if backend == "jit" and not numba_available():
        raise ValueError("backend 'jit' needs numba: pip install 'ann-tsmc-offboard[fast]'")
    if backend == "auto":
        backend = "jit" if fast else "python"
        if backend == "python" and not _SAID["python"]:
            _SAID["python"] = True
            print("offline_sim: numba is not installed, so the batch runs the laws in CPython "
                  "per member (exact, slow); pip install 'ann-tsmc-offboard[fast]' makes it fast",
                  file=sys.stderr)
    return backend


# -------------------------------------------------------------------- sinks

class _TraceSink:
    """Keeps everything; builds sim.py's trace dicts and metrics (small batches, tests)."""

    def __init__(self, bs: BatchSim):
        self.bs = bs
        B = bs.B
        self.states = np.empty((_CHUNK, 12, B))
        self._st = []
        # the records' steps and rows: position law (pk, pr), attitude law, weight norms
        self._rec = ([], [], [], [], [], [])

    def blocks(self, PK, PR, AK, AR, WK, WR):
        for rec, v in zip(self._rec, (PK.tolist(), PR, AK.tolist(), AR, WK.tolist(), WR)):
            rec.extend(v)

    def end_chunk(self, k0, k1, k_end):
        self._st.append(self.states[:k1 - k0].copy())

    def finish(self, XF, k_end, diverged, wall):
        bs = self.bs
        dt = bs.dt
        st_all = np.concatenate(self._st)                      # (n, 12, B)
        pk, pr, ak, arr, wk, wr = (np.array(r) for r in self._rec)
        out = []
        for b, cfg in enumerate(bs.cfgs):
            ke = int(k_end[b])
            states = np.concatenate([st_all[:ke, :, b], XF[None, :, b]])
            pm, am, wm = pk < ke, ak < ke, wk < ke
            tr = trace_dict(states, dt, bs.traj, pk[pm], pr[pm, :, b], ak[am], arr[am, :, b],
                            wk[wm], wr[wm, :, b])
            div = bool(diverged[b])
            if states.size and not np.all(np.isfinite(states)):
                div = True
            m = _metrics(tr, cfg, div, wall / bs.B, ke * dt)
            out.append(BatchResult(bs.controller, m, tr))
        return out


class _MetricsSink:
    """Streaming metrics (tracking_metrics' definitions) without keeping the traces."""

    def __init__(self, bs: BatchSim):
        self.bs = bs
        self.ref = np.ascontiguousarray(sample_table(bs.traj, np.arange(bs.n + 1) * bs.dt)[:, 0:3])
        self.start = bs.window_start_s

    def finish(self, XF, k_end, diverged, wall):
        bs = self.bs
        dt = bs.dt
        B = bs.B
        ma = self.ma                                         # the kernel's sums, rows MA_ROWS
        self.sq, self.cnt, self.emax = ma[0:3], ma[3], ma[4]
        self.last5, self.last10, self.tilt = ma[5].astype(int), ma[6].astype(int), ma[7]
        self.att_sq, self.att_cnt, self.tv, self.thr_tv = ma[9:11], ma[11], ma[12:15], ma[15]
        has = ma[20] != 0.0
        self.t_first, self.t_last = np.where(has, ma[21], np.nan), np.where(has, ma[22], np.nan)
        self.n_ctrl, self.sat_cnt, self.nn_pos, self.nn_att = ma[23], ma[24], ma[25], ma[26]
        # the final state x_{k_end} of every member
        ref_end = self.ref[k_end]                            # (B, 3)
        err = XF[0:3] - ref_end.T
        err3 = np.sqrt((err * err).sum(axis=0))
        win = k_end * dt >= self.start
        self.sq += np.where(win, err * err, 0.0)
        self.cnt += win
        self.emax = np.where(win, np.maximum(self.emax, err3), self.emax)
        self.last5 = np.where(~(err3 <= 0.05), k_end, self.last5)
        self.last10 = np.where(~(err3 <= 0.10), k_end, self.last10)
        c = np.cos(XF[6]) * np.cos(XF[7])
        self.tilt = np.maximum(self.tilt, np.arccos(np.clip(c, -1.0, 1.0)))
        self.finite = (ma[8] == 0.0) & np.isfinite(XF).all(axis=0)
        out = []
        for b, cfg in enumerate(bs.cfgs):
            N = int(k_end[b]) + 1
            m: dict[str, Any] = {}
            if self.cnt[b] > 0:
                m["pos_rms_3d_m"] = _f(math.sqrt(self.sq[:, b].sum() / self.cnt[b]))
                m["pos_max_3d_m"] = _f(self.emax[b])
                m["pos_rms_xyz_m"] = _list(np.sqrt(self.sq[:, b] / self.cnt[b]))
            else:
                m["pos_rms_3d_m"] = m["pos_max_3d_m"] = m["pos_rms_xyz_m"] = None
            for key, attr in (("settle_5cm_s", "last5"), ("settle_10cm_s", "last10")):
                last = int(getattr(self, attr)[b])
                m[key] = 0.0 if last < 0 else (None if last >= N - 1 else float((last + 1) * dt))
            m["att_rms_rad"] = (_list(np.sqrt(self.att_sq[:, b] / self.att_cnt[b]))
                                if self.att_cnt[b] > 0 else None)
            m["tilt_max_rad"] = _f(self.tilt[b])
            if self.n_ctrl[b] > 1:
                span = float(self.t_last[b] - self.t_first[b])
                m["torque_tv_nm_s"] = _list(self.tv[:, b] / span)
                m["thrust_tv_n_s"] = _f(self.thr_tv[b] / span)
            else:
                m["torque_tv_nm_s"] = m["thrust_tv_n_s"] = None
            m["saturation_frac"] = _f(self.sat_cnt[b] / self.n_ctrl[b]) if self.n_ctrl[b] > 0 else None
            m["nn_out_max"] = {"position": _f(self.nn_pos[b]) if np.isfinite(self.nn_pos[b]) else None,
                               "attitude": _f(self.nn_att[b]) if np.isfinite(self.nn_att[b]) else None}
            m["diverged"] = bool(diverged[b] or not self.finite[b])
            m["sim_s"] = _f(k_end[b] * dt)
            m["wall_s"] = _f(wall / B)
            m["window_start_s"] = bs.window_start_s
            m["unavailable"] = sorted(k for k in METRIC_KEYS if m.get(k) is None
                                      and k not in ("settle_5cm_s", "settle_10cm_s"))
            out.append(BatchResult(bs.controller, m, None))
        return out


# -------------------------------------------------------------------- entry points

def run_batch(cfgs: Sequence, controller: str = "ann-tsmc", record: str = "metrics",
              backend: str = "auto") -> list[BatchResult]:
    """Simulate the structurally identical ``cfgs`` as one batch (one process)."""
    return BatchSim(cfgs, controller).run(record, backend)


def _run_part(args):
    cfgs, controller, threads = args
    res = BatchSim(cfgs, controller, checked=True).run("metrics", threads=threads)
    return [r.metrics for r in res]


def split(items: Sequence, parts: int) -> list[list]:
    parts = max(1, min(parts, len(items)))
    q, r = divmod(len(items), parts)
    ends = [p * q + min(p, r) for p in range(parts + 1)]      # the first r parts one longer
    return [list(items[i:j]) for i, j in zip(ends, ends[1:])]


def local_plan(workers: int | None = None, threads: int | None = None) -> tuple[int, int]:
    """(processes, threads per process or None) for a local run. Default: one process, whose
    batches run a thread on every core (:func:`default_threads`: no fork, no second load of the
    compiled kernel, no pickling of members and results); ``workers`` alone: that many
    processes sharing the cores, ``default_threads(backend, workers)`` threads each (processes x
    threads <= cores); ``threads``: that many threads in each process."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 0):
        raise ValueError(f"workers must be an integer >= 1, or 0 for the default (got {workers!r})")
    if threads is not None:
        threads = check_threads(threads)
    return workers or 1, threads


def run_plan(workers: int | None = None, threads: int | None = None,
             client=None) -> tuple[int, int]:
    """(local processes, threads per part) of a :func:`run_many`: :func:`local_plan` without
    ``client``, its default threads ``default_threads(backend, processes)``; with one, (1,
    ``threads`` or 1)."""
    if client is None:
        procs, threads = local_plan(workers, threads)
        return procs, threads if threads is not None else default_threads(resolve_backend(), procs)
    return 1, (check_threads(threads) if threads is not None else 1)


def run_many(cfgs: Sequence, controller: str = "ann-tsmc", workers: int | None = None,
             client=None, max_batch: int = 256, threads: int | None = None) -> list[dict]:
    """Metrics of every configuration, batched by structure, the batches spread over processes
    and threads.

    ``workers``, ``threads``: local processes and threads per process (:func:`local_plan`;
    default one process with a thread per core); ``client``: a ``dask.distributed.Client`` to
    run the parts on instead (each part with ``threads`` threads, default 1: the Dask workers
    own the cores). The results do not depend on either.
    """
    cfgs = list(cfgs)
    procs, per_part = run_plan(workers, threads, client)
    nparts = procs if client is None else max(1, len(client.scheduler_info().get("workers", {})))
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cfgs):
        groups.setdefault(structure_key(c), []).append(i)
    tasks: list[tuple[list[int], list]] = []
    for idx in groups.values():
        nchunks = max(nparts, -(-len(idx) // max_batch))
        tasks += [(part, [cfgs[i] for i in part]) for part in split(idx, nchunks)]
    results: list[dict | None] = [None] * len(cfgs)
    payload = [(c, controller, per_part) for _, c in tasks]
    if client is not None:
        futs = client.map(_run_part, payload, pure=False)
        outs = client.gather(futs)
    elif procs == 1 or len(tasks) == 1:
        outs = [_run_part(p) for p in payload]
    else:
        import multiprocessing as mp
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ctx.Pool(min(procs, len(tasks))) as pool:
            outs = pool.map(_run_part, payload)
    for (idx, _), ms in zip(tasks, outs):
        for i, m in zip(idx, ms):
            results[i] = m
    return results  # type: ignore[return-value]
