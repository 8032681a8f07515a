"""offboard sim: the closed loop in one process, no network."""

from __future__ import annotations

HELP = "closed loop in one process (no network): trace, metrics, figures"

import json
import sys
from pathlib import Path

from ..config import dump_config, load_config
from ..control import CONTROLLERS


def add_arguments(p) -> None:
    from ..cli import add_config_args
    add_config_args(p)
    p.add_argument("--controller", default="ann-tsmc", choices=CONTROLLERS)
    p.add_argument("--out", default=None, help="directory for trace.npz, metrics.json, config.yaml, figures")
    p.add_argument("--metrics-json", default=None, help="also write the metrics to this file")
    p.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    p.add_argument("--backend", default="auto", choices=("auto", "python", "jit"),
                   help="python: the plain CPython loop; jit: the same loop compiled with numba "
                        "(extra 'fast'); auto (default): jit where it can run, else python")


def write_run_dir(out: Path, cfg, result, plots: bool) -> list[str]:
    import numpy as np
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "trace.npz", **result.trace)
    (out / "metrics.json").write_text(json.dumps(result.metrics, indent=2) + "\n")
    (out / "config.yaml").write_text(dump_config(cfg))
    written = ["trace.npz", "metrics.json", "config.yaml"]
    if plots:
        from .. import plots as plotmod
        written += plotmod.figures_from_sim(result.trace, out, title=result.controller)
    return written


def print_metrics(m: dict, file=None) -> None:
    file = sys.stdout if file is None else file   # resolved per call (stdout may be swapped)
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, list):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k}: {fmt(x)}" for k, x in v.items()) + "}"
        return str(v)
    for k, v in m.items():
        if k == "unavailable" and not v:
            continue
        print(f"  {k:16s} {fmt(v)}", file=file)


def run(args) -> int:
    cfg = load_config(args.config, args.overrides)
    from offline_sim.sim import simulate     # lazy: only the simulating commands need it
    try:
        result, backend, load_s = simulate(cfg, args.controller, args.backend)
    except ValueError as e:
        print(f"offboard sim: {e}", file=sys.stderr)
        return 2
    from ..records import TrackingWindow, judge
    # the whole simulated run is the window; it is never cut short
    judge(result.metrics, TrackingWindow(None, None, float(cfg.scenario.duration_s), True,
                                         "the scenario's end"), cfg.daemon.tracking_bound_m)
    result.metrics["tracking_window"] = {"planned_s": float(cfg.scenario.duration_s),
                                         "cut_short": False, "ended_by": "the scenario's end"}
    loaded = f", compiled loop loaded in {load_s:.2f} s before the clock" if backend == "jit" else ""
    print(f"offboard sim: {args.controller}, {result.metrics['sim_s']:.2f} s simulated in "
          f"{result.metrics['wall_s']:.3f} s wall "
          f"({result.metrics['sim_s'] / max(result.metrics['wall_s'], 1e-9):.0f}x real time; "
          f"backend {backend}{loaded})"
          + ("  DIVERGED" if result.metrics["diverged"] else ""))
    print_metrics(result.metrics)
    if args.out:
        from .run import _have_matplotlib
        plots = not args.no_plots and _have_matplotlib()
        files = write_run_dir(Path(args.out), cfg, result, plots)
        print(f"wrote {args.out}: {', '.join(files)}")
        if not args.no_plots and not plots:
            print("(matplotlib is not installed: no figures; pip install '.[plot]')")
    if args.metrics_json:
        Path(args.metrics_json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.metrics_json).write_text(json.dumps(result.metrics, indent=2) + "\n")
    return 0
