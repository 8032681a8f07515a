"""Where does memory grow per sample? Flies the demo in one process and in simulation time
(tests/inprocess_flight.py: the daemon's core and the SITL's server, no sockets), takes
tracemalloc snapshots at two tracking times and prints the allocation sites that grew.

    python scripts/soak_memory.py [--t1 60] [--t2 120] [--top 15] [--in-memory]

By default the records are streamed as ``offboard demo`` streams them (the daemon's trace to
trace.csv, the SITL's truth to truth.npz, in a temporary directory); ``--in-memory`` keeps
them in memory (the sans-I/O defaults, as both programs did before the soak work).

Measurement only (not CI); the bounded versions are tests/test_soak_memory.py.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.inprocess_flight import InProcessFlight, soak_config  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t1", type=float, default=60.0, help="first snapshot [tracking s]")
    ap.add_argument("--t2", type=float, default=120.0, help="second snapshot [tracking s]")
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--in-memory", action="store_true", help="keep the records in memory")
    args = ap.parse_args()
    import tempfile
    from offboard.daemon import DaemonCore, Phase
    from offboard.records import TraceWriter
    from plant_sitl.truth import TruthRecorder
    cfg = soak_config(args.t2 + 5.0)
    tmp = Path(tempfile.mkdtemp(prefix="soak-memory-"))
    if args.in_memory:
        fl = InProcessFlight(cfg)
    else:
        fl = InProcessFlight(cfg, make_core=lambda c: DaemonCore(c, trace_writer=TraceWriter(tmp / "trace.csv")))
        fl.srv.truth = TruthRecorder(tmp / "truth.npz")
    snaps: dict = {}
    t_track = [None]

    def on_step(f):
        core = f.core
        if core.phase is Phase.TRACK and t_track[0] is None:
            t_track[0] = f.srv.t_s
            tracemalloc.start(args.frames)
            snaps["t0"] = tracemalloc.take_snapshot()
        if t_track[0] is None:
            return
        tt = f.srv.t_s - t_track[0]
        for key, at in (("t1", args.t1), ("t2", args.t2)):
            if key not in snaps and tt >= at:
                snaps[key] = tracemalloc.take_snapshot()
                print(f"snapshot {key} at tracking t = {tt:.2f} s: traced "
                      f"{tracemalloc.get_traced_memory()[0] / 1e6:.2f} MB", flush=True)
    w0 = time.monotonic()
    core = fl.core

    def stepper(f):
        on_step(f)
        if "t2" in snaps:           # stop after the second snapshot
            raise StopIteration
    try:
        fl.run(1e9, on_step=stepper)
    except StopIteration:
        pass
    print(f"flown in {time.monotonic() - w0:.1f} s wall; daemon samples {core.samples}, "
          f"setpoints {core.setpoints_sent}")
    for a, b in (("t0", "t1"), ("t1", "t2")):
        diff = snaps[b].compare_to(snaps[a], "traceback")
        print(f"\n== growth {a} -> {b}: top {args.top} allocation sites ==")
        for st in diff[:args.top]:
            if st.size_diff <= 0:
                continue
            frames = " <- ".join(f"{Path(fr.filename).name}:{fr.lineno}" for fr in st.traceback)
            print(f"  {st.size_diff / 1e3:+10.1f} kB {st.count_diff:+8d} blocks  {frames}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
