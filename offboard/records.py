"""One run directory per flight of the daemon:

    flight.tlog    every MAVLink packet in and out (pymavlink-readable, written by the adapter)
    trace.csv      one row per position sample stepped on (offboard.daemon.TRACE_FIELDS):
                   state (ENU), reference, command, thrust_norm, q_ned_frd, sliding
                   variables, network output, weight norm; ``offboard run``/``demo`` stream
                   it during the flight (TraceWriter: binary float64 rows, as PX4's logger
                   writes binary, converted to CSV after the flight) and compute the metrics
                   and figures from the file chunk by chunk, so memory does not grow with
                   the flight
    metrics.json   offboard.metrics.tracking_metrics over the tracking phase, from telemetry
                   (what the daemon cannot observe, e.g. torques, is null and listed under
                   ``unavailable``), plus ``loop`` (achieved rate, period jitter,
                   telemetry-to-setpoint latency), ``daemon`` (counters, exit, phases)
    config.yaml    the effective configuration
    fig*.png       the figures of ``offboard sim`` (with matplotlib)
"""

from __future__ import annotations

import asyncio
import csv
import json
import math
import struct
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from .config import dump_config
from .daemon import PHASE_CODES, TRACE_FIELDS, Phase, trace_row
from .metrics import tracking_metrics
from .metrics_stream import TrackingAccumulator

TRACK_CODE = PHASE_CODES[Phase.TRACK]
MAX_PLOT_POINTS = 1000
FLIGHT_CODES = {PHASE_CODES[Phase.TAKEOFF], PHASE_CODES[Phase.TRACK]}
READ_CHUNK_ROWS = 500


class TraceWriter:
    """Streams the daemon's trace to disk as it is flown (``DaemonCore(trace_writer=)``), so
    a long flight does not keep its trace in memory.

    ``add(entry)`` only queues the raw entry; every ``chunk_rows`` entries the chunk is
    flattened (:func:`offboard.daemon.trace_row`) and appended to ``bin_path`` as float64
    rows (cheap: no text formatting in the loop), from the event loop after the current
    callback (``call_soon``: after the setpoint has gone to ``sendto``), or at once without a
    running loop. At most ``chunk_rows`` entries (x ``MAX_BACKLOG_CHUNKS`` if the loop never
    gets round to it) are held. ``close()`` writes ``path`` (trace.csv) from the binary
    rows, chunk by chunk, byte-identical to :func:`write_trace_csv` of the whole trace;
    ``remove_binary()`` then deletes them. ``read_path`` is what readers read meanwhile."""
    CHUNK_ROWS = 100
    MAX_BACKLOG_CHUNKS = 10

    def __init__(self, path: Path, chunk_rows: int = CHUNK_ROWS):
        self.path = Path(path)
        self.bin_path = self.path.with_suffix(".bin")
        self.chunk_rows = int(chunk_rows)
        self._f = open(self.bin_path, "wb")
        self._pack = struct.Struct(f"<{len(TRACE_FIELDS)}d").pack
        self._buf: list = []
        self._scheduled = False
        self.rows_written = 0          # rows on disk (flushed)
        self.flight_rows = 0           # of which in take-off or tracking (for the figures)
        self.closed = False

    @property
    def read_path(self) -> Path:
        return self.path if self.closed else self.bin_path

    def add(self, entry: tuple) -> None:
        self._buf.append(entry)
        n = len(self._buf)
        if n >= self.chunk_rows and not self._scheduled:
            try:
                loop = asyncio.get_running_loop()
            except RuntimeError:
                self.flush()
            else:
                self._scheduled = True
                loop.call_soon(self.flush)
        elif n >= self.chunk_rows * self.MAX_BACKLOG_CHUNKS:
            self.flush()

    def flush(self) -> None:
        self._scheduled = False
        if self.closed:
            return
        buf, self._buf = self._buf, []
        pack = self._pack
        out = []
        for e in buf:
            row = trace_row(e)
            if row[2] in FLIGHT_CODES:
                self.flight_rows += 1
            out.append(pack(*row))
        self._f.write(b"".join(out))
        self._f.flush()
        self.rows_written += len(buf)

    def close(self) -> None:
        if not self.closed:
            self.flush()
            self._f.close()
            write_trace_csv(self.path, iter_trace_chunks(self.bin_path, self.rows_written))
            self.closed = True

    def remove_binary(self) -> None:
        """Delete the binary rows once trace.csv is written and no reader needs them."""
        if self.closed:
            self.bin_path.unlink(missing_ok=True)


def iter_trace_chunks(path: Path, max_rows: Optional[int] = None,
                      chunk_rows: Optional[int] = None) -> Iterator[np.ndarray]:
    """trace.csv (or TraceWriter's binary rows, ``.bin``) as float arrays of at most
    ``chunk_rows`` rows (READ_CHUNK_ROWS, as it is at the call, when None; the first
    ``max_rows`` rows only, if given): a long trace is read without holding it in memory."""
    if chunk_rows is None:
        chunk_rows = READ_CHUNK_ROWS
    left = math.inf if max_rows is None else int(max_rows)
    width = len(TRACE_FIELDS)
    if Path(path).suffix == ".bin":
        with open(path, "rb") as f:
            while left > 0:
                a = np.fromfile(f, dtype="<f8", count=int(min(chunk_rows, left)) * width)
                rows = a.size // width
                if not rows:
                    return
                left -= rows
                yield a[:rows * width].reshape(rows, width)
        return
    with open(path, newline="") as f:
        next(f, None)
        while left > 0:
            lines = list(islice(f, int(min(chunk_rows, left))))
            if not lines:
                return
            left -= len(lines)
            yield np.loadtxt(lines, delimiter=",", ndmin=2).reshape(len(lines), len(TRACE_FIELDS))


def trace_array(core) -> np.ndarray:
    """The whole trace as one array (in memory, or read back from a streamed trace.csv)."""
    w = getattr(core, "trace_writer", None)
    if w is not None:
        w.flush()
        chunks = list(iter_trace_chunks(w.read_path, w.rows_written))
        return np.concatenate(chunks) if chunks else np.zeros((0, len(TRACE_FIELDS)))
    if not core.trace:
        return np.zeros((0, len(TRACE_FIELDS)))
    return np.array(core.trace_rows(), dtype=float)


def col(tr: np.ndarray, *names) -> np.ndarray:
    idx = [TRACE_FIELDS.index(n) for n in names]
    return tr[:, idx] if len(idx) > 1 else tr[:, idx[0]]


def write_trace_csv(path: Path, tr) -> None:
    """trace.csv from a trace array, or from an iterable of row chunks (floats: repr, exact)."""
    chunks = (tr,) if isinstance(tr, np.ndarray) else tr
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRACE_FIELDS)
        for c in chunks:
            w.writerows([repr(v) for v in row] for row in c.tolist())


@dataclass(frozen=True)
class TrackingWindow:
    """The samples both metric sets (telemetry and ground truth) are computed over: vehicle
    time (time_boot_ms) from the start of the tracking phase to the last sample the daemon
    stepped on in it. ``completed``: the tracking phase ran its ``planned_s`` to the end
    (the flight went on to DESCEND or LAND); otherwise it was cut short (a signal, a breach,
    a lost link, the mode taken) and ``ended_by`` says how."""
    t0_tb: Optional[int]
    last_tb: Optional[int]
    planned_s: float
    completed: bool
    ended_by: str

    @property
    def tracked_s(self) -> float:
        if self.t0_tb is None or self.last_tb is None:
            return 0.0
        return (self.last_tb - self.t0_tb) / 1000.0

    def select(self, time_boot_ms: np.ndarray) -> np.ndarray:
        """The samples inside the window (a boolean mask)."""
        tb = np.asarray(time_boot_ms)
        if self.t0_tb is None or self.last_tb is None:
            return np.zeros(tb.shape, bool)
        return (tb >= self.t0_tb) & (tb <= self.last_tb)

    def as_dict(self) -> dict:
        return {"t0_time_boot_ms": self.t0_tb, "last_time_boot_ms": self.last_tb,
                "tracked_s": self.tracked_s, "planned_s": self.planned_s,
                "cut_short": not self.completed, "ended_by": self.ended_by}


def tracking_window(core) -> TrackingWindow:
    """The tracking window of a flight (see :class:`TrackingWindow`); one definition for
    metrics.json and truth_metrics.json."""
    completed = "descend" in core.phase_times or "land" in core.phase_times
    if completed:
        ended_by = "the trajectory's end"
    elif core.track_t0_tb is None:
        ended_by = (f"no tracking phase (exit {core.exit_code}: {core.reason})" if core.done
                    else "no tracking phase")
    else:
        ended_by = f"exit {core.exit_code}: {core.reason}" if core.done else "the flight did not end"
    return TrackingWindow(core.track_t0_tb, getattr(core, "track_last_tb", None),
                          float(core.cfg.daemon.track_vehicle_s), completed, ended_by)


def tracking_verdict(m: dict, window: TrackingWindow, bound_m: float) -> str:
    """One word for a metrics dict, by the first rule that holds:

    ``diverged``     the error left 10 m, went non-finite, or the tilt passed 90 deg
                     (inside the window);
    ``cut_short``    the tracking phase did not run to its end (or never began);
    ``missed_bound`` pos_rms_3d_m over the metrics window is above ``bound_m``
                     (``daemon.tracking_bound_m``), or could not be measured;
    ``ok``           otherwise."""
    if m.get("diverged"):
        return "diverged"
    if not window.completed:
        return "cut_short"
    rms = m.get("pos_rms_3d_m")
    if rms is None or not rms <= bound_m:
        return "missed_bound"
    return "ok"


def judge(m: dict, window: TrackingWindow, bound_m: float) -> dict:
    """``m`` with its ``tracking_window``, ``tracking_bound_m`` and ``verdict``."""
    m["tracking_window"] = window.as_dict()
    m["tracking_bound_m"] = bound_m
    m["verdict"] = tracking_verdict(m, window, bound_m)
    return m


class ClockSpan:
    """Both clocks over the tracking window's trace rows: the daemon's (``recv_s``: wall
    time live, simulation time in a replay) and the vehicle's (``time_boot_ms``). The loop
    rate in vehicle time is what the controller ran at; their ratio is the speed-up over
    real time (1 live against a real vehicle, many times more in lockstep)."""

    def __init__(self):
        self.n = 0
        self.first: Optional[tuple] = None      # (recv_s, time_boot_ms)
        self.last: Optional[tuple] = None

    def add(self, rows: np.ndarray) -> None:
        if len(rows):
            if self.first is None:
                self.first = (float(rows[0, 0]), float(rows[0, 1]))
            self.last = (float(rows[-1, 0]), float(rows[-1, 1]))
            self.n += len(rows)

    def summary(self) -> dict:
        if self.n < 2:
            return {"rate_vehicle_hz": None, "speedup_over_real_time": None}
        vehicle_s = (self.last[1] - self.first[1]) / 1000.0
        daemon_s = self.last[0] - self.first[0]
        return {"rate_vehicle_hz": (self.n - 1) / vehicle_s if vehicle_s > 0 else None,
                "speedup_over_real_time": vehicle_s / daemon_s if daemon_s > 0 else None}


def _telemetry_series(trk: np.ndarray, t0_tb) -> tuple:
    """t (s from ``t0_tb``), position, reference and the other series of the trace rows
    ``trk``, as keywords of tracking_metrics and TrackingAccumulator.add."""
    t = (col(trk, "time_boot_ms") - t0_tb) / 1000.0
    att = col(trk, "roll_rad", "pitch_rad", "yaw_rad")
    series = {"att": att, "att_ref": col(trk, "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad"),
              "tilt": np.arccos(np.clip(np.cos(att[:, 0]) * np.cos(att[:, 1]), -1.0, 1.0)),
              "thrust": col(trk, "cmd_thrust_n"),
              "nn_pos": np.linalg.norm(col(trk, "nn_x", "nn_y", "nn_z"), axis=1)}
    pos, ref = col(trk, "pos_e_m", "pos_n_m", "pos_u_m"), col(trk, "ref_e_m", "ref_n_m", "ref_u_m")
    return t, pos, ref, series


def telemetry_metrics(core, tr: np.ndarray, wall_s: Optional[float] = None,
                      clocks: Optional[ClockSpan] = None) -> dict:
    """Tracking metrics of the tracking phase, from the telemetry the daemon saw
    (``clocks``, if given, is fed the window's rows)."""
    d = core.cfg.daemon
    win = tracking_window(core)
    sel = win.select(col(tr, "time_boot_ms")) if len(tr) else np.zeros(0, bool)
    trk = tr[sel]
    if clocks is not None:
        clocks.add(trk)
    if len(trk) < 2 or core.track_t0_tb is None:
        m = tracking_metrics(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                             window_start_s=d.metrics_start_s)
        m["diverged"] = None
        m["unavailable"] = sorted(set(m["unavailable"]) | {"diverged"})
        return judge(m, win, d.tracking_bound_m)
    t, pos, ref, series = _telemetry_series(trk, core.track_t0_tb)
    m = tracking_metrics(t, pos, ref, window_start_s=d.metrics_start_s, att_t=t, ctrl_t=t,
                         sim_s=float(t[-1] - t[0]), wall_s=wall_s, **series)
    return judge(m, win, d.tracking_bound_m)


def telemetry_metrics_streamed(core, path: Path, wall_s: Optional[float] = None,
                               clocks: Optional[ClockSpan] = None) -> dict:
    """As :func:`telemetry_metrics`, from a streamed trace.csv read chunk by chunk."""
    d = core.cfg.daemon
    win = tracking_window(core)
    acc = TrackingAccumulator(d.metrics_start_s, att=True, ctrl=True, tilt=True, nn=True)
    n = 0
    for tr in iter_trace_chunks(path):
        trk = tr[win.select(col(tr, "time_boot_ms"))]
        if len(trk):                    # (never without a tracking phase: the window is empty)
            n += len(trk)
            if clocks is not None:
                clocks.add(trk)
            t, pos, ref, series = _telemetry_series(trk, core.track_t0_tb)
            acc.add(t, pos, ref, **series)
    if n < 2 or core.track_t0_tb is None:
        return telemetry_metrics(core, np.zeros((0, len(TRACE_FIELDS))), wall_s)
    return judge(acc.result(sim_s=acc.t_last - acc.t_first, wall_s=wall_s), win, d.tracking_bound_m)


def _enu_from_ned(ned) -> np.ndarray:
    """Rows of NED vectors as rows of ENU vectors."""
    ned = np.asarray(ned, dtype=float)
    return np.stack([ned[:, 1], ned[:, 0], -ned[:, 2]], axis=1)


def _truth_series(core, win: TrackingWindow, truth: dict) -> tuple:
    """t (s from the tracking start), ground-truth position (ENU) and the daemon's reference
    of the truth rows (``time_boot_ms``, ``pos_ned_m``) inside the window."""
    tb = np.asarray(truth["time_boot_ms"], dtype=float)
    sel = win.select(tb)
    t = (tb[sel] - core.track_t0_tb) / 1000.0
    ref = np.array([core.track_ref(float(x)).pos_enu_m for x in t]).reshape(-1, 3)
    return t, _enu_from_ned(np.asarray(truth["pos_ned_m"], dtype=float)[sel]), ref


def ground_truth_metrics(core, truth: dict) -> dict:
    """Tracking metrics of the SITL's ground truth (truth.npz) against the daemon's reference,
    aligned by the vehicle clock (time_boot_ms) over the same tracking window."""
    d = core.cfg.daemon
    win = tracking_window(core)
    if core.track_t0_tb is None or core.track_ref is None:
        return judge({"pos_rms_3d_m": None, "diverged": None, "note": "no tracking phase"},
                     win, d.tracking_bound_m)
    t, pos_enu, ref = _truth_series(core, win, truth)
    return judge(tracking_metrics(t, pos_enu, ref, window_start_s=d.metrics_start_s,
                                  sim_s=float(t[-1] - t[0]) if len(t) else None),
                 win, d.tracking_bound_m)


def iter_npz_chunks(path: Path, names, chunk_rows: int = READ_CHUNK_ROWS) -> Iterator[dict]:
    """The arrays ``names`` of an uncompressed or compressed npz (np.savez's layout), a
    chunk of rows at a time: {name: array of at most chunk_rows rows}."""
    import zipfile
    with zipfile.ZipFile(path) as zf:
        streams = {}
        try:
            for name in names:
                f = zf.open(name + ".npy")
                version = np.lib.format.read_magic(f)
                read_hdr = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                            else np.lib.format.read_array_header_2_0)
                shape, fortran, dtype = read_hdr(f)
                if fortran and len(shape) > 1:
                    raise ValueError(f"{path}: {name} is Fortran-ordered")
                row = int(np.prod(shape[1:])) if len(shape) > 1 else 1
                streams[name] = (f, shape, dtype, row)
            n = min(s[1][0] for s in streams.values()) if streams else 0
            done = 0
            while done < n:
                k = min(chunk_rows, n - done)
                out = {}
                for name, (f, shape, dtype, row) in streams.items():
                    a = np.frombuffer(f.read(k * row * dtype.itemsize), dtype=dtype)
                    out[name] = a.reshape((k,) + tuple(shape[1:]))
                done += k
                yield out
        finally:
            for f, *_ in streams.values():
                f.close()


def ground_truth_metrics_npz(core, path: Path) -> dict:
    """As :func:`ground_truth_metrics`, reading truth.npz a chunk at a time."""
    d = core.cfg.daemon
    win = tracking_window(core)
    if core.track_t0_tb is None or core.track_ref is None:
        return judge({"pos_rms_3d_m": None, "diverged": None, "note": "no tracking phase"},
                     win, d.tracking_bound_m)
    acc = TrackingAccumulator(d.metrics_start_s)
    for ch in iter_npz_chunks(path, ("time_boot_ms", "pos_ned_m")):
        acc.add(*_truth_series(core, win, ch))          # (an empty chunk adds nothing)
    return judge(acc.result(sim_s=(acc.t_last - acc.t_first) if acc.n else None),
                 win, d.tracking_bound_m)


def _clean(o):
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    return o


def write_run_dir(out: Path, core, loop_stats, *, url: str = "", wall_s: Optional[float] = None,
                  plots: bool = True, extra: Optional[dict] = None) -> dict:
    """Write trace.csv, metrics.json, config.yaml and the figures; returns the metrics."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    writer = getattr(core, "trace_writer", None)
    clocks = ClockSpan()
    if writer is not None:          # streamed during the flight: read back chunk by chunk
        writer.close()
        if writer.path != out / "trace.csv":
            raise ValueError(f"the trace was streamed to {writer.path}, not into {out}")
        trace, rows, max_rows = writer.bin_path, core.trace_len, writer.rows_written
        m = telemetry_metrics_streamed(core, trace, wall_s, clocks)   # the same rows, faster
    else:
        trace = trace_array(core)
        rows, max_rows = len(trace), None
        write_trace_csv(out / "trace.csv", trace)
        m = telemetry_metrics(core, trace, wall_s, clocks)
    m["source"] = "telemetry (LOCAL_POSITION_NED, ATTITUDE_QUATERNION) of the tracking phase"
    m["loop"] = {"tracking": {**loop_stats.summary({TRACK_CODE}), **clocks.summary()},
                 "all": loop_stats.summary(None), "endpoint": loop_stats.endpoint}
    m["daemon"] = {"exit_code": core.exit_code, "reason": core.reason, "connect": url,
                   "phases": core.phase_times, "track_t0_time_boot_ms": core.track_t0_tb,
                   "takeoff_point_enu_m": core.origin_enu,
                   "stop_requests": [list(r) for r in getattr(core, "stop_requests", ())],
                   "time_base_us": getattr(loop_stats, "time_base_us", None), **core.stats()}
    if extra:
        m.update(extra)
    m = _clean(m)
    (out / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    (out / "config.yaml").write_text(dump_config(core.cfg))
    files = ["flight.tlog", "trace.csv", "metrics.json", "config.yaml"]
    if plots and rows:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            pass
        else:
            files += write_figures(out, core, trace, max_rows)
    m["_files"] = files
    return m


def flight_rows_for_figures(trace, max_rows: Optional[int] = None, codes=FLIGHT_CODES,
                            max_points: int = MAX_PLOT_POINTS) -> np.ndarray:
    """The take-off and tracking rows (phases ``codes``) of a trace, thinned to every k-th
    (at most ``max_points``: a figure needs no more, which keeps plotting fast). ``trace``
    is an array, or a streamed trace.csv (or its binary rows) read in two passes."""
    codes = list(codes)

    def chunks():
        if isinstance(trace, np.ndarray):
            return [trace]
        return iter_trace_chunks(Path(trace), max_rows)

    n = sum(int(np.isin(col(tr, "phase"), codes).sum()) for tr in chunks())
    step = int(np.ceil(n / max_points)) if n > max_points else 1
    keep = []
    i0 = 0
    for tr in chunks():
        fl = tr[np.isin(col(tr, "phase"), codes)]
        first = (-i0) % step                 # index in this chunk of the next kept row
        keep.append(fl[first::step])
        i0 += len(fl)
    return np.concatenate(keep) if keep else np.zeros((0, len(TRACE_FIELDS)))


def write_figures(out: Path, core, trace, max_rows: Optional[int] = None) -> list[str]:
    """The figures of a flight's trace (an array or a streamed trace file)."""
    from . import plots as plotmod
    fl = flight_rows_for_figures(trace, max_rows)
    if len(fl) < 2:
        return []
    t0 = core.track_t0_tb if core.track_t0_tb is not None else fl[0, 1]
    t = (col(fl, "time_boot_ms") - t0) / 1000.0
    data = {"t": t, "pos": col(fl, "pos_e_m", "pos_n_m", "pos_u_m"),
            "pos_ref": col(fl, "ref_e_m", "ref_n_m", "ref_u_m"),
            "att_t": t, "att": col(fl, "roll_rad", "pitch_rad", "yaw_rad"),
            "att_ref": col(fl, "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad"),
            "w_t": t, "pos_w_norm": col(fl, "w_norm"), "att_w_norm": None}
    return plotmod.figures(data, out, title="(offboard run, telemetry)")


# the phases in which the daemon flies against its own reference (the error figure's rows)
REFERENCE_CODES = {PHASE_CODES[Phase.TAKEOFF], PHASE_CODES[Phase.TRACK], PHASE_CODES[Phase.DESCEND]}
MAX_ERROR_POINTS = 4000


def write_error_figure(out: Path, core, trace=None, truth_path: Optional[Path] = None) -> list[str]:
    """Fig. 7 (:func:`offboard.plots.error_figure`) of a daemon flight: position and attitude
    tracking errors from take-off to landing, from telemetry (the trace: ``trace`` is an
    array, a trace file, or None for the core's own trace) and, with ``truth_path``, from the
    SITL's ground truth at the same samples (time_boot_ms) against the same reference. The
    errors exist where the daemon flew against its reference (take-off, tracking, descent);
    the landing after it (NAV_LAND or a failsafe's action) is shaded to the disarm."""
    from . import frames
    from . import plots as plotmod
    if trace is None:
        w = getattr(core, "trace_writer", None)
        trace = w.read_path if w is not None else trace_array(core)
    fl = flight_rows_for_figures(trace, codes=REFERENCE_CODES, max_points=MAX_ERROR_POINTS)
    if len(fl) < 2:
        return []
    tb = col(fl, "time_boot_ms")
    t0 = core.track_t0_tb if core.track_t0_tb is not None else tb[0]
    t = (tb - t0) / 1000.0
    pos_ref = col(fl, "ref_e_m", "ref_n_m", "ref_u_m")
    att_ref = col(fl, "cmd_roll_rad", "cmd_pitch_rad", "cmd_yaw_rad")
    series = [plotmod.ErrorSeries("telemetry", t, col(fl, "pos_e_m", "pos_n_m", "pos_u_m") - pos_ref,
                                  t, plotmod.wrap_angle(col(fl, "roll_rad", "pitch_rad", "yaw_rad")
                                                        - att_ref))]
    if truth_path is not None and Path(truth_path).is_file():
        keys = ("time_boot_ms", "pos_ned_m", "q_ned_frd")
        kept: dict = {k: [] for k in keys}
        for ch in iter_npz_chunks(truth_path, keys):
            keep = np.isin(ch["time_boot_ms"], tb)
            for k in keys:
                kept[k].append(ch[k][keep])
        if sum(len(a) for a in kept["time_boot_ms"]):
            ttb_a, ned, q = (np.concatenate(kept[k]) for k in keys)
            idx = np.searchsorted(tb, ttb_a)           # the trace row of each truth sample
            enu = _enu_from_ned(ned)
            att = np.array([frames.paper_euler_from_q_ned_frd(tuple(r)) for r in q]).reshape(-1, 3)
            tt = (ttb_a - t0) / 1000.0
            series.append(plotmod.ErrorSeries("ground truth", tt, enu - pos_ref[idx], tt,
                                              plotmod.wrap_angle(att - att_ref[idx])))
    names = {PHASE_CODES[p]: p.value for p in (Phase.TAKEOFF, Phase.TRACK, Phase.DESCEND)}
    ph = col(fl, "phase")
    times = {code: t[ph == code] for code in set(ph.tolist())}     # each phase's, selected once
    spans = [(names[int(code)], float(tc[0]), float(tc[-1]))
             for code, tc in sorted(times.items(), key=lambda kv: kv[1][0])]
    t_end = float(t[-1])
    if core.last_pos_tb is not None and (core.last_pos_tb - t0) / 1000.0 > t_end:
        end = (core.last_pos_tb - t0) / 1000.0
        spans.append(("failsafe" if "failsafe" in core.phase_times else "land", t_end, end))
        t_end = end
    title = "(offboard run" + (", telemetry and ground truth)" if len(series) > 1 else ", telemetry)")
    return plotmod.error_figure(series, out, title=title, spans=spans,
                                bound_m=core.cfg.daemon.tracking_bound_m,
                                t_range=(float(t[0]), t_end))
