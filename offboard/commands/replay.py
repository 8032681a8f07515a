"""offboard replay: feed a recorded flight's received packets, with their recorded times,
through the daemon's core (no sockets, no wall clock) and compare the setpoints it produces
with the recorded ones."""

from __future__ import annotations

HELP = "replay a flight.tlog through the daemon's core and compare its setpoints with the recorded ones"

import json
import sys
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("tlog", help="a run directory's flight.tlog (recorded by offboard run/demo)")
    p.add_argument("--config", default=None,
                   help="configuration (default: config.yaml beside the tlog, as recorded)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V",
                   help="override a config key for the replay, e.g. --set position_controller.k1=2")
    p.add_argument("--tolerance", type=float, default=0.0, metavar="X",
                   help="largest absolute setpoint-field difference that still exits 0 (default 0)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="the flight's signing key file, if it flew signed (so that the frames it "
                        "rejected are rejected again)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")


def run(args) -> int:
    from ..config import load_config
    from ..replay import ReplayError, read_recorded_ending, read_time_base, replay_daemon_flight
    tlog = Path(args.tlog)
    cfg_path = Path(args.config) if args.config else tlog.with_name("config.yaml")
    if not tlog.is_file():
        print(f"offboard replay: no such tlog {tlog}", file=sys.stderr)
        return 2
    if not cfg_path.is_file():
        print(f"offboard replay: no configuration {cfg_path} (give --config)", file=sys.stderr)
        return 2
    cfg = load_config(str(cfg_path), list(args.overrides))
    key = None
    if args.signing_key:
        from ..transport.codec import read_signing_key_file
        key = read_signing_key_file(args.signing_key)
    ending = read_recorded_ending(tlog)
    try:
        result = replay_daemon_flight(cfg, tlog.read_bytes(), signing_key=key,
                                      time_base_us=read_time_base(tlog), ending=ending)
    except ReplayError as exc:
        print(f"offboard replay: {exc}", file=sys.stderr)
        return 2
    c = result.comparison
    within = c.within(args.tolerance)
    # the ending must be the recorded one too (exit code and reason), when it is known
    same_end = ending is None or (result.exit_code == ending.exit_code
                                  and result.reason == ending.reason)
    ok = within and same_end
    if args.json:
        json.dump({**c.as_dict(), "tolerance": args.tolerance, "within_tolerance": within,
                   "config": str(cfg_path), "overrides": list(args.overrides),
                   "replayed_exit_code": result.exit_code, "replayed_reason": result.reason,
                   "recorded_exit_code": ending.exit_code if ending else None,
                   "recorded_reason": ending.reason if ending else None,
                   "stop_requests_replayed": [list(r) for r in ending.stop_requests] if ending else [],
                   "ending_matches": same_end if ending else None, "ok": ok},
                  sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(f"offboard replay: {tlog} with {cfg_path}"
              + (f" + {' '.join(args.overrides)}" if args.overrides else "")
              + f": {len(result.incoming)} received packets fed over {result.span_s:.2f} s"
              + (f", {len(ending.stop_requests)} stop request(s) made again at their recorded "
                 f"times ({', '.join(f'{w} at {t:.3f} s' for t, w in ending.stop_requests)})"
                 if ending and ending.stop_requests else ""))
        print(c.report())
        if ending is None:
            end = "recorded ending unknown (no metrics.json beside the tlog)"
        elif same_end:
            end = "as recorded"
        else:
            end = f"but the recording ended exit {ending.exit_code} ({ending.reason})"
        print(f"replayed core: exit {result.exit_code} ({result.reason}), {end}; "
              f"{c.verdict(args.tolerance)}")
    return 0 if ok else 1
