"""offboard proxy: a UDP proxy with seedable loss, delay, jitter, duplication, reordering and
corruption, both directions, to put between the daemon and a vehicle (or the SITL)."""

from __future__ import annotations

HELP = "UDP fault-injection proxy (loss, delay, jitter, duplicate, reorder, corrupt), both directions"

import asyncio
import json
import signal
import sys


def add_arguments(p) -> None:
    p.add_argument("--listen", required=True, metavar="HOST:PORT",
                   help="where the client sends (HOST defaults to 127.0.0.1); the first sender is adopted")
    p.add_argument("--to", required=True, metavar="HOST:PORT", help="where datagrams are forwarded")
    p.add_argument("--loss", type=float, default=0.0, metavar="P", help="drop probability 0..1")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="one-way delay, seconds")
    p.add_argument("--jitter", type=float, default=0.0, metavar="S",
                   help="extra uniform 0..S delay, order kept")
    p.add_argument("--duplicate", type=float, default=0.0, metavar="P", help="duplicate probability")
    p.add_argument("--reorder", type=float, default=0.0, metavar="P",
                   help="probability a datagram is held back --reorder-s so later ones overtake it")
    p.add_argument("--reorder-s", type=float, default=0.02, metavar="S")
    p.add_argument("--corrupt", type=float, default=0.0, metavar="P", help="flip one bit, probability")
    p.add_argument("--cut-after", type=float, default=None, metavar="S",
                   help="cut the link (drop everything) S seconds after start")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault models (reply direction: seed+1)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: until SIGINT/SIGTERM)")
    p.add_argument("--stats-json", default=None, metavar="PATH", help="write the final counters here")
    p.add_argument("--exit-with-parent", type=int, default=None, metavar="PID",
                   help="stop when process PID (the one that started it) is gone: no orphans")


async def _watch_parent(stop, pid) -> None:
    import os
    while not stop.is_set():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            stop.set()
            return
        except PermissionError:
            pass
        await asyncio.sleep(0.5)


async def _serve(proxy, duration, exit_with_parent=None) -> None:
    await proxy.start()
    print(f"offboard proxy: listening on {proxy.local[0]}:{proxy.local[1]} -> {proxy.to[0]}:{proxy.to[1]} "
          f"faults {proxy.spec.describe()} seed {proxy.seed}", flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):
            pass
    watch = None
    if exit_with_parent is not None:
        watch = asyncio.ensure_future(_watch_parent(stop, exit_with_parent))
    try:
        await asyncio.wait_for(stop.wait(), timeout=duration)
    except asyncio.TimeoutError:
        pass
    finally:
        if watch is not None:
            watch.cancel()
        proxy.close()


def run(args) -> int:
    from dataclasses import asdict
    from ..faults import FaultSpec, UdpFaultProxy, parse_hostport
    try:
        spec = FaultSpec(loss=args.loss, delay=args.delay, jitter=args.jitter,
                         duplicate=args.duplicate, reorder=args.reorder, corrupt=args.corrupt,
                         reorder_s=args.reorder_s, cut_at=args.cut_after)
        listen = parse_hostport(args.listen)
        to = parse_hostport(args.to)
    except ValueError as exc:
        print(f"offboard proxy: {exc}", file=sys.stderr)
        return 2
    proxy = UdpFaultProxy(listen, to, spec, seed=args.seed)
    # a port in use is a BindError naming it: offboard.cli.main says so, exit 2
    asyncio.run(_serve(proxy, args.duration, args.exit_with_parent))
    st = asdict(proxy.snapshot())
    print("offboard proxy: " + json.dumps(st), flush=True)
    if args.stats_json:
        with open(args.stats_json, "w", encoding="utf-8") as f:
            json.dump(st, f, indent=1)
    return 0
