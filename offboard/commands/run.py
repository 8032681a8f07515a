"""offboard run: fly the position ANN-TSMC through MAVLink against a PX4 (or the bundled SITL)."""

from __future__ import annotations

HELP = "fly the trajectory through MAVLink against PX4 or plant-sitl (the companion daemon)"

import asyncio
import gc
import os
import sys
import time
from pathlib import Path

SIGNING_ENV = "MAVLINK_SIGNING_KEY_FILE"


def add_arguments(p) -> None:
    from ..cli import add_config_args
    add_config_args(p)
    p.add_argument("--connect", default=None, metavar="URL",
                   help="udpin:HOST:PORT (default daemon.connect = udpin:127.0.0.1:14540), "
                        "udpout:HOST:PORT, udpin://HOST:PORT, a serial device[:BAUD]")
    p.add_argument("--trajectory", default=None,
                   help="scenario.trajectory.name (paper, hover, step, figure8, waypoints)")
    p.add_argument("--no-arm", action="store_true", help="wait for an operator to arm")
    p.add_argument("--out", default=None, help="run directory (default runs/run-<UTC time>)")
    p.add_argument("--metrics-json", default=None, help="also write the metrics to this file")
    p.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    add_signing_arg(p)


def add_signing_arg(p) -> None:
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help=f"MAVLink 2 signing: a file holding a passphrase whose SHA-256 is the key "
                        f"(default: ${SIGNING_ENV})")


def signing_key_path(args):
    return args.signing_key or os.environ.get(SIGNING_ENV) or None


def overrides_of(args) -> list[str]:
    ov = list(args.overrides)
    if getattr(args, "trajectory", None):
        ov.append(f"scenario.trajectory.name={args.trajectory}")
    if getattr(args, "no_arm", False):
        ov.append("daemon.arm=false")
    return ov


def default_out(prefix: str) -> Path:
    return Path("runs") / f"{prefix}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}"


def fly(cfg, url_text: str, out: Path, *, signing_key_file=None, plots: bool = True,
        quiet: bool = False, ready=None, extra_after=None, stats=None, after_flight=None,
        log_hook=None, drain=None, error_figure: bool = True):
    """Run one flight; returns (core, metrics). Writes the run directory (with
    ``error_figure``, Fig. 7 from telemetry after the flight; the demo draws it itself, with
    the ground truth beside)."""
    from ..console import LogPrinter
    from ..daemon import DaemonCore
    from ..daemon_io import LoopStats, open_link, parse_url, run_core
    from ..records import TraceWriter, write_run_dir
    from ..transport.clock import MonotonicClock
    from ..transport.codec import read_signing_key_file
    from ..transport.tlog import TlogWriter
    # what can be refused (URL, key file, port in use, serial device) is refused before
    # anything is written: such an error (a UsageError, exit 2) leaves no run directory
    url = parse_url(url_text)
    key = read_signing_key_file(signing_key_file) if signing_key_file else None
    link = open_link(url)
    try:
        clock = MonotonicClock()
        show = None if quiet else LogPrinter()
        plots = plots and _have_matplotlib()
        fig_child: dict = {}

        def log(now, level, text):
            if show is not None:
                show(now, level, text, core.last_pos_tb)
            if log_hook is not None:
                log_hook(now, level, text, core)
            # the figures show take-off and tracking: draw them in a forked child while the
            # vehicle descends and lands (matplotlib takes seconds)
            if (plots and level == "phase" and text in ("descend", "land", "failsafe")
                    and "pid" not in fig_child and hasattr(os, "fork")):
                fig_child["pid"] = _fork_figures(out, core)
        out.mkdir(parents=True, exist_ok=True)
        # the trace goes to trace.csv as it is flown (memory stays bounded on long flights)
        core = DaemonCore(cfg, log=log, trace_writer=TraceWriter(out / "trace.csv"))
        if key is not None:
            core.codec.setup_signing(key, now_us=clock.wall_us(), require_signing=True)
        stats = stats if stats is not None else LoopStats()
        w0 = time.monotonic()
        # the trace grows by one tuple per sample and holds no cycles: keep the cyclic garbage
        # collector from rescanning it (a full collection over a long flight costs milliseconds
        # in the loop); garbage cycles, if any, are collected after the flight
        gc_was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            with TlogWriter(out / "flight.tlog") as tlog:
                asyncio.run(run_core(core, url, tlog=tlog, clock=clock, stats=stats, ready=ready,
                                     drain=drain, link=link))
        finally:
            gc.unfreeze()
            if gc_was_enabled:
                gc.enable()
            if show is not None:
                show.flush()
    finally:
        link.close()              # (run_core took it over, unless something failed before)
    wall = time.monotonic() - w0
    if after_flight is not None:
        after_flight(core)
    extra = extra_after(core) if extra_after else None
    m = write_run_dir(out, core, stats, url=str(url), wall_s=wall,
                      plots=plots and "pid" not in fig_child, extra=extra)
    if "pid" in fig_child:
        _, status = os.waitpid(fig_child["pid"], 0)
        figs = sorted(p.name for p in out.glob("fig*.png"))
        if status != 0 or not figs:
            print(f"offboard: drawing the figures failed (status {status})", file=sys.stderr)
        m["_files"] = m["_files"] + figs
    if plots and error_figure:
        m["_files"] = m["_files"] + draw_error_figure(out, core, core.trace_writer.bin_path)
    core.trace_writer.remove_binary()          # the figures child read it; trace.csv is written
    return core, m


def draw_error_figure(out: Path, core, trace, truth_path=None) -> list[str]:
    """Fig. 7 after the flight (offboard.records.write_error_figure); a failure to draw is
    reported and costs nothing else."""
    from ..records import write_error_figure
    try:
        return write_error_figure(out, core, trace, truth_path)
    except Exception as exc:                  # noqa: BLE001  (a figure never fails a flight)
        print(f"offboard: drawing the error figure failed: {exc!r}", file=sys.stderr)
        return []


def _have_matplotlib() -> bool:
    """Whether the figures can be drawn, without importing matplotlib (0.15 s before the first
    heartbeat): the forked child that draws them imports it."""
    import importlib.util
    return importlib.util.find_spec("matplotlib") is not None


def _fork_figures(out: Path, core) -> int:
    from ..records import trace_array, write_figures
    w = core.trace_writer
    if w is not None:                   # the child reads the rows flushed so far
        w.flush()
        trace, max_rows = w.read_path, w.rows_written
    else:
        trace, max_rows = trace_array(core), None
    pid = os.fork()
    if pid == 0:                        # child: draw, never return into the event loop
        code = 1
        try:
            os.nice(5)
            write_figures(out, core, trace, max_rows)
            code = 0
        except BaseException:           # noqa: BLE001  (the parent reports the status)
            pass
        finally:
            os._exit(code)
    return pid


def run(args) -> int:
    from ..config import load_config
    cfg = load_config(args.config, overrides_of(args))
    url = args.connect or cfg.daemon.connect
    out = Path(args.out) if args.out else default_out("run")
    core, m = fly(cfg, url, out, signing_key_file=signing_key_path(args), plots=not args.no_plots)
    if args.metrics_json:
        import json
        Path(args.metrics_json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.metrics_json).write_text(json.dumps({k: v for k, v in m.items() if k != "_files"}, indent=2) + "\n")
    print_summary(m, out)
    return int(core.exit_code)


def describe_verdict(m: dict) -> str:
    """One line for a metrics dict's verdict (offboard.records.tracking_verdict)."""
    v = m.get("verdict")
    rms, bound = m.get("pos_rms_3d_m"), m.get("tracking_bound_m")
    w = m.get("tracking_window") or {}
    if v == "ok":
        return f"ok (pos_rms_3d_m {rms:.4g} m <= daemon.tracking_bound_m {bound:g} m)"
    if v == "missed_bound":
        got = f"{rms:.4g} m" if rms is not None else "not measured"
        return f"missed_bound: pos_rms_3d_m {got} > daemon.tracking_bound_m {bound:g} m"
    if v == "cut_short":
        return (f"cut_short: tracked {w.get('tracked_s', 0.0):.2f} s of {w.get('planned_s', 0.0):g} s "
                f"({w.get('ended_by', '')})")
    if v == "diverged":
        mx, tilt = m.get("pos_max_3d_m"), m.get("tilt_max_rad")
        return ("diverged: the error left 10 m, went non-finite, or the tilt passed 90 deg"
                + (f" (pos_max_3d_m {mx:.4g} m" if mx is not None else " (pos_max_3d_m n/a")
                + (f", tilt_max_rad {tilt:.3g})" if tilt is not None else ")"))
    return "n/a"


def print_summary(m: dict, out: Path, truth: dict | None = None, file=None) -> None:
    file = file if file is not None else sys.stdout
    def f(v, unit=""):
        if v is None:
            return "n/a"
        return f"{v:.4g}{unit}" if isinstance(v, float) else f"{v}{unit}"
    lp = m.get("loop", {}).get("tracking", {})
    d = m.get("daemon", {})
    rows = [("exit", f"{d.get('exit_code')} ({d.get('reason')})")]
    if truth is not None:
        rows.append(("tracking (ground truth)", describe_verdict(truth)))
    rows.append(("tracking (telemetry)", describe_verdict(m)))
    if truth is not None:
        rows.append(("pos_rms_3d_m (ground truth)", f(truth.get("pos_rms_3d_m"))))
        rows.append(("pos_max_3d_m (ground truth)", f(truth.get("pos_max_3d_m"))))
    speedup = lp.get("speedup_over_real_time")
    rows += [("pos_rms_3d_m (telemetry)", f(m.get("pos_rms_3d_m"))),
             ("pos_max_3d_m (telemetry)", f(m.get("pos_max_3d_m"))),
             ("tilt_max_rad", f(m.get("tilt_max_rad"))),
             ("loop rate (tracking, vehicle time)", f(lp.get("rate_vehicle_hz"), " Hz")),
             ("speed-up over real time", f"{speedup:.3g}x" if speedup is not None else "n/a"),
             ("latency p50 / p99 (wall)", f"{f(lp.get('latency_p50_ms'), ' ms')} / {f(lp.get('latency_p99_ms'), ' ms')}"),
             ("setpoints sent", f(d.get("setpoints_sent"))),
             ("run directory", f"{out} ({', '.join(m.get('_files', []))})")]
    w = max(len(r[0]) for r in rows)
    for k, v in rows:
        print(f"  {k:<{w}}  {v}", file=file)
