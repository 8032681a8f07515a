"""Tracking under a bad link (``offboard bench link``).

Flies ``offboard demo --proxy SPEC`` (the bundled SITL, the daemon, and an ``offboard proxy``
between them, both directions) for each row: loss 0/5/10/20/30 % alone, one-way delay
0/10/20/50 ms alone, and 10 % loss with 20 ms delay together; prints the ground-truth
``pos_rms_3d_m`` over the tracking window (after its first ``metrics_start_s``).

To stay quick it runs the SITL at ``--speed`` (default 2) times real time, with the proxy's
times scaled to simulation time, and a shortened helix (``--track-s``, default 10 s of
tracking) with a quick boot and landing, and ``daemon.link_lost_s=10`` (at 30 % loss the
3 s heartbeat rule would often end the flight). Not a test: the figures depend on the machine.
"""

from __future__ import annotations

HELP = "tracking pos_rms_3d_m through a lossy / delayed link (loss 0-30 %, delay 0-50 ms)"

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROWS = [(0.0, 0.0), (0.05, 0.0), (0.10, 0.0), (0.20, 0.0), (0.30, 0.0),
        (0.0, 0.010), (0.0, 0.020), (0.0, 0.050), (0.10, 0.020)]
# link_lost_s 10: at 30 % loss four 1 Hz heartbeats in a row are lost often enough that the
# daemon's heartbeat rule (missing 3 s after it was due) ends some flights, correctly; the
# benchmark measures tracking
QUICK = ["sitl.arming_refused_after_boot_s=0.5", "sitl.px4.MPC_LAND_SPEED=1.5",
         "sitl.px4.COM_DISARM_LAND=0.5", "daemon.prime_vehicle_s=0.5", "daemon.link_lost_s=10"]


def add_arguments(p) -> None:
    p.add_argument("--speed", type=float, default=2.0, help="SITL speed factor (default 2)")
    p.add_argument("--track-s", type=float, default=10.0, help="tracking duration (default 10 s)")
    p.add_argument("--seed", type=int, default=1, help="proxy seed")
    p.add_argument("--config", default=None, help="configuration (default: the bundled flight.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V")
    p.add_argument("--rows", default=None,
                   help="only these rows, e.g. '0.1:0.02,0.3:0' (loss:delay_s)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the table as JSON")
    p.add_argument("--keep", default=None, metavar="DIR", help="keep the run directories here")


def fly(loss: float, delay: float, args, workdir: Path) -> dict:
    out = workdir / f"loss{loss:g}-delay{delay:g}"
    spec = f"loss={loss!r},delay={delay!r},seed={args.seed}"
    cmd = [sys.executable, "-m", "offboard.cli", "demo", "--out", str(out), "--no-plots", "--quiet",
           "--speed", f"{args.speed:g}", "--proxy", spec]
    if args.config:
        cmd += ["--config", args.config]
    for ov in QUICK + [f"daemon.track_vehicle_s={args.track_s!r}"] + list(args.overrides):
        cmd += ["--set", ov]
    w0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    wall = time.monotonic() - w0
    row = {"loss": loss, "delay_s": delay, "exit": r.returncode, "wall_s": wall,
           "pos_rms_3d_m": None, "pos_max_3d_m": None, "setpoints_lost": None,
           "telemetry_lost": None}
    tm = out / "truth_metrics.json"
    if tm.is_file():
        t = json.loads(tm.read_text())
        row["pos_rms_3d_m"] = t.get("pos_rms_3d_m")
        row["pos_max_3d_m"] = t.get("pos_max_3d_m")
    px = out / "proxy.json"
    if px.is_file():
        p = json.loads(px.read_text())
        row["telemetry_lost"] = p["up"]["dropped"]
        row["setpoints_lost"] = p["down"]["dropped"]
    mj = out / "metrics.json"
    if mj.is_file():
        row["reason"] = json.loads(mj.read_text()).get("daemon", {}).get("reason")
    if r.returncode != 0:
        row["error"] = [row.get("reason") or ((r.stderr or r.stdout).strip().splitlines() or [""])[-1]]
    return row


def run(args) -> int:
    rows = ROWS
    if args.rows:
        rows = [tuple(float(x) for x in part.split(":")) for part in args.rows.split(",")]
    print(f"offboard bench link: demo through offboard proxy, SITL at speed x{args.speed:g}, "
          f"helix tracked {args.track_s:g} s, proxy seed {args.seed}")
    print(f"  {'loss':>5s} {'delay_ms':>8s}  {'pos_rms_3d_m':>12s} {'pos_max_3d_m':>12s}  "
          f"{'exit':>4s}  {'lost up/down':>12s}  {'wall_s':>6s}")
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        for loss, delay in rows:
            row = fly(loss, delay, args, Path(args.keep or tmp))
            table.append(row)
            f = lambda v: "n/a" if v is None else f"{v:.5f}"
            lost = (f"{row['telemetry_lost']}/{row['setpoints_lost']}"
                    if row["telemetry_lost"] is not None else "-")
            print(f"  {loss * 100:>4.0f}% {delay * 1e3:>8.0f}  {f(row['pos_rms_3d_m']):>12s} "
                  f"{f(row['pos_max_3d_m']):>12s}  {row['exit']:>4d}  {lost:>12s}  {row['wall_s']:>6.1f}"
                  + (f"  {row['error'][0]}" if row.get("error") else ""), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(table, indent=1) + "\n")
    return 0 if all(r["exit"] == 0 for r in table) else 1
