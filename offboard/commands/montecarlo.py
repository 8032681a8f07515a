"""offboard montecarlo: randomised plants, disturbances, initial states and link delays on the
batched simulator; success rate, distributions, reproducible worst cases."""

from __future__ import annotations

HELP = "Monte Carlo robustness on the batched simulator (summary.json, histograms, worst cases)"

import contextlib
import sys
from pathlib import Path

from ..program import count


def add_scale_out_args(p) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="local processes (default: 1, this process, with a thread per core)")
    p.add_argument("--threads", type=count, default=None,
                   help="threads per process stepping the batch (default: the cores divided "
                        "among the processes; the results do not depend on it)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on a Dask distributed scheduler instead (pip install '.[dask]')")


def connect_scheduler(address: str | None):
    """A dask.distributed Client for ``address``, to use in a ``with`` (it closes the client;
    no address: a context of None, no client). Clear error without dask."""
    if not address:
        return contextlib.nullcontext()
    try:
        from dask.distributed import Client
    except ImportError:
        raise SystemExit("offboard: --scheduler needs dask: pip install 'ann-tsmc-offboard[dask]' "
                         "(or pip install 'dask[distributed]')") from None
    try:
        return Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise SystemExit(f"offboard: cannot reach the Dask scheduler at {address}: {exc}") from None


def add_arguments(p) -> None:
    from ..cli import add_config_args
    add_config_args(p)
    p.add_argument("--n", type=int, default=None, help="members (default: montecarlo.n)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: montecarlo.seed)")
    p.add_argument("--out", default=None, help="directory for summary.json and histograms.png")
    p.add_argument("--no-plots", action="store_true")
    add_scale_out_args(p)


def run(args) -> int:
    from ..config import load_config
    cfg = load_config(args.config, args.overrides)      # validates the file and the --set lines
    n = args.n if args.n is not None else cfg.montecarlo.n
    seed = args.seed if args.seed is not None else cfg.montecarlo.seed
    if n < 1:
        print("offboard montecarlo: --n must be >= 1", file=sys.stderr)
        return 2
    if cfg.attitude_controller.law != "tsmc":
        print("offboard montecarlo: the batched simulator flies the sliding-mode attitude law "
              f"only (attitude_controller.law is {cfg.attitude_controller.law!r}; "
              "--set attitude_controller.law=tsmc, or offboard sim for one run)", file=sys.stderr)
        return 2
    from offline_sim.montecarlo import run_montecarlo, write_outputs
    with connect_scheduler(args.scheduler) as client:
        res = run_montecarlo(args.config, n, seed, args.overrides, workers=args.workers, client=client,
                             threads=args.threads)
    s = res.summary
    st = s["stats"]
    print(f"offboard montecarlo: {n} members, seed {seed}: {s['sim_s_total']:.0f} vehicle-s in "
          f"{s['wall_s']:.2f} s wall = {s['throughput_vehicle_s_per_s']:.0f} vehicle-s/s")
    print(f"  success rate {100 * s['success_rate']:.1f} % (not diverged and pos_rms_3d_m < "
          f"{s['success_bound_pos_rms_m']:g} m), diverged {s['diverged']}")
    for key in ("pos_rms_3d_m", "tilt_max_rad", "torque_tv_roll_pitch_nm_s"):
        d = st[key]
        if d.get("count"):
            print(f"  {key:26s} min {d['min']:.4g}  median {d['median']:.4g}  p95 {d['p95']:.4g}  max {d['max']:.4g}")
    print("  worst cases (pos_rms_3d_m), reproducible:")
    for c in s["worst_pos_rms"][:3]:
        v = c["pos_rms_3d_m"]
        print(f"    member {c['member']}: pos_rms_3d_m {v if v is None else format(v, '.4g')}"
              f"{'  DIVERGED' if c['diverged'] else ''}\n      {c['command']}")
    if args.out:
        files = write_outputs(res, Path(args.out), plots=not args.no_plots)
        print(f"wrote {args.out}: {', '.join(files)}")
    return 0
