"""Throughput of the batched simulator (``offboard bench batch``).

Prints simulated vehicle-seconds per wall second for B members (default 256) at the config's
plant rate, in one process (the loop alone, on ``--threads`` threads, default one per core,
and on one thread) and split over processes (end to end), beside the single-vehicle
``offline_sim.sim.run`` figure; each figure is the median of ``--repeat`` runs (the machine
may be shared: look at the spread).
"""

from __future__ import annotations

HELP = "batched-simulation throughput (vehicle-s per wall s) beside the single-vehicle figure"

import os
import statistics
import time

from ..program import count


def add_arguments(p) -> None:
    from ..cli import add_config_args
    add_config_args(p)
    p.add_argument("--batch", type=int, default=256, help="members B")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per member (the scenario is 20 s)")
    p.add_argument("--repeat", type=count, default=3, help="runs per figure")
    p.add_argument("--workers", type=int, default=None, help="processes for the split run (default: cores)")
    p.add_argument("--threads", type=count, default=None,
                   help="threads of the one-process loop (default: one per core)")


def run(args) -> int:
    from ..config import load_config
    from offline_sim.batch import BatchSim, run_many
    from offline_sim.sim import run as simulate
    base = list(args.overrides) + [f"scenario.duration_s={args.duration}",
                                   f"scenario.metrics_start_s={min(2.0, args.duration / 2)}"]
    cfg0 = load_config(args.config, base)
    B = args.batch
    # members differ (mass, inertia, disturbance), as in a Monte Carlo batch
    cfgs = [load_config(args.config, base + [f"plant.mass_scale={1.0 + 0.3 * i / max(B - 1, 1)!r}",
                                             f"plant.inertia_scale={1.3 - 0.3 * i / max(B - 1, 1)!r}",
                                             f"scenario.disturbance.scale={1.0 + 4.0 * (i % 7) / 6!r}"])
            for i in range(B)]
    workers = args.workers or os.cpu_count() or 1
    single, one, one1, split = [], [], [], []
    for _ in range(args.repeat):
        r = simulate(cfg0)
        single.append(r.metrics["sim_s"] / r.metrics["wall_s"])
        bs = BatchSim(cfgs)
        bs.run("metrics", threads=args.threads)
        threads = bs.threads     # BatchSim's default (one per core) when not given, at most B
        one.append(B * args.duration / bs.wall_s)
        if threads > 1:          # the same loop on one thread, for the threads' share
            bs = BatchSim(cfgs)
            bs.run("metrics", threads=1)
            one1.append(B * args.duration / bs.wall_s)
        t0 = time.perf_counter()
        run_many(cfgs, workers=workers)
        split.append(B * args.duration / (time.perf_counter() - t0))
    med = statistics.median
    print(f"config {args.config or 'configs/flight.yaml'}: plant {cfg0.sim.plant_rate_hz:g} Hz, attitude "
          f"{cfg0.attitude_controller.rate_hz:g} Hz, position {cfg0.position_controller.rate_hz:g} Hz, "
          f"{args.duration:g} s per member, {args.repeat} repeats, {os.cpu_count()} cores "
          f"(load average {os.getloadavg()[0]:.2f})")
    print(f"  single vehicle (offline_sim.sim.run):     median {med(single):8.1f} vehicle-s/s  "
          f"(min {min(single):.1f}, max {max(single):.1f})")
    print(f"  batch B={B}, 1 process (loop only):      median {med(one):8.1f} vehicle-s/s  "
          f"(min {min(one):.1f}, max {max(one):.1f}); {threads} thread{'s' if threads > 1 else ''}")
    if one1:
        print(f"  batch B={B}, 1 process, 1 thread (loop):  median {med(one1):8.1f} vehicle-s/s  "
              f"(min {min(one1):.1f}, max {max(one1):.1f})")
    print(f"  batch B={B}, {workers} processes (end to end): median {med(split):8.1f} vehicle-s/s  "
          f"(min {min(split):.1f}, max {max(split):.1f})")
    print(f"  speed-up over single vehicle: {med(split) / med(single):.1f}x; batch backend: {bs.backend}")
    return 0
