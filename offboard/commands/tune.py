"""offboard tune: PSO / GA gain search on Monte Carlo batches of the batched simulator."""

from __future__ import annotations

HELP = "search gains (PSO or GA) against a Monte Carlo objective; writes a loadable YAML"

import shlex
import sys
from pathlib import Path


def add_arguments(p) -> None:
    from ..cli import add_config_args
    from .montecarlo import add_scale_out_args
    add_config_args(p)
    p.add_argument("--method", choices=("pso", "ga"), default="pso")
    p.add_argument("--budget", type=int, default=2000,
                   help="single-vehicle simulations the search may spend (candidates x --mc-n)")
    p.add_argument("--seed", type=int, default=0, help="search seed (also the search batch's draw)")
    p.add_argument("--out", default="tune-out", help="directory for best.yaml, tune.json, convergence.png")
    p.add_argument("--objective", choices=("worst", "tracking", "torque"), default="worst",
                   help="worst: max pos_rms_3d_m + torque-weight x max roll/pitch torque_tv_nm_s "
                        "(the acceptance objective); tracking: mean pos_rms_3d_m; torque: mean torque TV")
    p.add_argument("--torque-weight", type=float, default=0.001)
    p.add_argument("--mc-n", type=int, default=16, help="Monte Carlo members per candidate")
    p.add_argument("--heldout-n", type=int, default=64, help="members of the held-out batch")
    p.add_argument("--heldout-seed", type=int, default=None, help="default: seed + 1000003")
    p.add_argument("--pop", type=int, default=12, help="swarm / population size")
    p.add_argument("--span", type=float, default=3.0,
                   help="search each gain within [baseline / span, baseline x span] (schema bounds apply)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_scale_out_args(p)


def run(args) -> int:
    from ..config import load_config
    cfg = load_config(args.config, args.overrides)    # validate first
    if cfg.attitude_controller.law != "tsmc":
        print("offboard tune: the batched simulator flies the sliding-mode attitude law only "
              f"(attitude_controller.law is {cfg.attitude_controller.law!r}; "
              "--set attitude_controller.law=tsmc)", file=sys.stderr)
        return 2
    if args.budget < args.mc_n or args.mc_n < 1 or args.heldout_n < 1:
        print("offboard tune: need --budget >= --mc-n >= 1 and --heldout-n >= 1", file=sys.stderr)
        return 2
    from offline_sim.tune import tune, write_outputs
    from .montecarlo import connect_scheduler
    with connect_scheduler(args.scheduler) as client:
        res = tune(args.config, args.method, args.budget, args.seed, args.overrides, args.objective,
                   args.torque_weight, args.mc_n, args.heldout_n, args.heldout_seed, args.pop, args.span,
                   workers=args.workers, client=client, progress=not args.quiet,
                   threads=args.threads)
    ov = res["objective_values"]
    cmd = "offboard tune " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 2 else "offboard tune"
    out = Path(args.out)
    files = write_outputs(res, out / "best.yaml", cmd, plots=not args.no_plots)
    print(f"offboard tune: {res['method']}, {res['sims_search']} sims in {res['search_wall_s']:.1f} s")
    print(f"  objective '{res['objective']}' on the search batch ({res['mc_n_search']} members): "
          f"baseline {ov['baseline_search']:.6g}, best {ov['best_search']:.6g}")
    imp = ov["heldout_improvement"]
    print(f"  held-out batch ({res['heldout_n']} members, seed {res['heldout_seed']}): baseline "
          f"{ov['baseline_heldout']:.6g}, best {ov['best_heldout']:.6g}"
          + (f"  ({100 * imp:.1f} % lower)" if imp is not None else ""))
    print(f"  best: {' '.join('--set ' + o for o in res['best_overrides'])}")
    print(f"wrote {out}: {', '.join(files)}")
    return 0
