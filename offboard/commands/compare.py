"""offboard compare: every controller on the same scenario, one table (JSON and Markdown)."""

from __future__ import annotations

HELP = "every controller on the same scenario, one table (JSON and Markdown)"

import json
from pathlib import Path

from ..config import load_config
from ..control import CONTROLLERS

COLUMNS = [("pos_rms_3d_m", "pos RMS [m]"), ("pos_max_3d_m", "pos max [m]"),
           ("settle_10cm_s", "settle 10cm [s]"), ("settle_5cm_s", "settle 5cm [s]"),
           ("att_rms_rad", "att RMS r/p [rad]"), ("tilt_max_rad", "tilt max [rad]"),
           ("torque_tv_nm_s", "torque TV r/p/y [N m/s]"), ("saturation_frac", "rotor sat"),
           ("diverged", "diverged"), ("wall_s", "wall [s]")]


def add_arguments(p) -> None:
    from ..cli import add_config_args
    add_config_args(p)
    p.add_argument("--controllers", default=",".join(CONTROLLERS),
                   help="comma-separated subset of " + ", ".join(CONTROLLERS))
    p.add_argument("--out", default=None, help="directory for compare.json and compare.md")


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "/".join(_cell(x) for x in v)
    return str(v)


def markdown_table(results: dict) -> str:
    head = "| controller | " + " | ".join(h for _, h in COLUMNS) + " |"
    sep = "|---" * (len(COLUMNS) + 1) + "|"
    rows = [f"| {name} | " + " | ".join(_cell(m.get(k)) for k, _ in COLUMNS) + " |"
            for name, m in results.items()]
    return "\n".join([head, sep] + rows) + "\n"


def run(args) -> int:
    cfg = load_config(args.config, args.overrides)
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if bad:
        raise SystemExit(f"offboard compare: unknown controller(s) {bad}")
    from offline_sim.sim import run as simulate
    results = {name: simulate(cfg, name).metrics for name in names}
    table = markdown_table(results)
    print(table, end="")
    out = Path(args.out) if args.out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.json").write_text(json.dumps(results, indent=2) + "\n")
        (out / "compare.md").write_text(table)
        print(f"wrote {out / 'compare.json'} and {out / 'compare.md'}")
    return 0
