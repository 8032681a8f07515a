"""offboard inspect: what a .tlog holds (systems, message rates, corrupt frames and radio noise,
link gaps, reboots, estimator resets, altitude, timeline)."""

from __future__ import annotations

HELP = ("summarise a .tlog: systems, message counts and rates, corrupt frames and radio noise, "
        "link gaps, reboots, estimator resets, altitude, timeline")

import json
import sys


def add_arguments(p) -> None:
    p.add_argument("tlog", help="a .tlog file (8-byte big-endian microseconds + MAVLink frame per record)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--max-timeline", type=int, default=None, metavar="N",
                   help="show at most N timeline entries in the human output")


def run(args) -> int:
    from ..logtools import format_summary, inspect_tlog
    try:
        summary = inspect_tlog(args.tlog)
    except OSError as exc:
        print(f"offboard inspect: cannot read {args.tlog}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        json.dump(summary, sys.stdout, indent=1, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(format_summary(summary, max_timeline=args.max_timeline))
    return 0
