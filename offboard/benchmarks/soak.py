"""Soak (``offboard bench soak``): a long demo flight on a repeating trajectory, watching the
resident memory of both processes and checking that every packet is accounted for.

Not part of CI (an hour of simulated flight takes a while; ``--sim-s`` shortens it). It runs
``offboard demo`` (lockstep by default) as a child process, samples VmRSS of the demo (the
daemon) and of its SITL every ``--sample-s`` wall seconds, and at the end compares:

* the daemon's sent datagrams with the SITL's received ones (loopback: nothing is dropped),
* the SITL's sent datagrams with the daemon's received ones plus those the SITL sent after
  the daemon had closed its socket (dropped by the kernel; counted from the SITL's tlog),
* each side's counters with its own tlog records.
"""

from __future__ import annotations

HELP = "soak: long demo flight, RSS growth of both processes, packet accounting (not CI)"

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("--sim-s", type=float, default=3600.0, help="simulated tracking time [s]")
    p.add_argument("--speed", type=float, default=None, help="--speed K instead of lockstep")
    p.add_argument("--sample-s", type=float, default=2.0, help="RSS sampling period [wall s]")
    p.add_argument("--out", default=None, help="run directory (default: a temporary one)")
    p.add_argument("--rss-limit-mb", type=float, default=5.0, help="allowed RSS growth per process")


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _tlog_counts(path: Path, own_compid: int) -> tuple[int, int, float | None]:
    """(records sent by us, records received, wall time of the last received record)."""
    from offboard.transport.tlog import read_tlog
    sent = recv = 0
    last_rx = None
    for t_us, pkt in read_tlog(path):
        # MAVLink 2: compid at byte 6; MAVLink 1: byte 4
        compid = pkt[6] if pkt[0] == 0xFD else pkt[4]
        if compid == own_compid:
            sent += 1
        else:
            recv += 1
            last_rx = t_us
    return sent, recv, last_rx


def _sitl_sent_after(path: Path, t_us_after: int) -> int:
    from offboard.transport.tlog import read_tlog
    n = 0
    for t_us, pkt in read_tlog(path):
        compid = pkt[6] if pkt[0] == 0xFD else pkt[4]
        if compid == 1 and t_us > t_us_after:
            n += 1
    return n


def run(args) -> int:
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="soak-"))
    sets = ["scenario.trajectory.name=figure8", f"daemon.track_vehicle_s={args.sim_s:g}",
            # the figure-8 starts at its centre: no long descent from the helix's top
            "daemon.descend_height_m=1.0"]
    cmd = [sys.executable, "-m", "offboard", "demo", "--out", str(out), "--no-plots", "--quiet"]
    cmd += ["--speed", str(args.speed)] if args.speed else ["--lockstep"]
    for s in sets:
        cmd += ["--set", s]
    print("offboard bench soak:", " ".join(cmd[2:]))
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    samples: dict[str, list[tuple[float, int]]] = {"daemon": [], "sitl": []}
    sitl_pid = None
    while proc.poll() is None:
        time.sleep(args.sample_s)
        now = time.monotonic() - t0
        r = _rss_kb(proc.pid)
        if r:
            samples["daemon"].append((now, r))
        if sitl_pid is None:
            kids = _children(proc.pid)
            sitl_pid = kids[0] if kids else None
        if sitl_pid:
            r = _rss_kb(sitl_pid)
            if r:
                samples["sitl"].append((now, r))
    log = proc.stdout.read()
    wall = time.monotonic() - t0
    print(f"  demo exit {proc.returncode}, {wall:.1f} s wall, run directory {out}")
    ok = proc.returncode == 0
    for name, s in samples.items():
        if len(s) < 3:
            print(f"  {name:6s} RSS: too few samples")
            continue
        # growth after warm-up: the first 20 % of the samples are start-up and take-off
        w = s[max(1, len(s) // 5):]
        growth_mb = (w[-1][1] - w[0][1]) / 1024.0
        peak_mb = max(v for _, v in s) / 1024.0
        good = growth_mb <= args.rss_limit_mb
        ok &= good
        print(f"  {name:6s} RSS: start {w[0][1] / 1024:.1f} MB, end {w[-1][1] / 1024:.1f} MB, "
              f"growth {growth_mb:+.2f} MB (limit {args.rss_limit_mb:g}), peak {peak_mb:.1f} MB "
              f"{'ok' if good else 'OVER'}")
    try:
        m = json.loads((out / "metrics.json").read_text())
        ep = m["loop"]["endpoint"]
        d_sent, d_recv = ep["sent"], ep["received"]
        sitl_line = [l for l in (out / "sitl.log").read_text().splitlines()
                     if l.startswith("plant-sitl stopped")][-1]
        off = sitl_line.split("| offboard:")[1].split("|")[0]
        s_recv = int(re.search(r"datagrams=(\d+)", off).group(1))
        s_sent = int(re.search(r"sent=(\d+)", off).group(1))
        gcs = sitl_line.split("| gcs:")[1].split("|")[0]
        s_sent_gcs = int(re.search(r"sent=(\d+)", gcs).group(1))
        s_recv_gcs = int(re.search(r"datagrams=(\d+)", gcs).group(1))
        ft_sent, ft_recv, last_rx = _tlog_counts(out / "flight.tlog", 191)
        st_sent, st_recv, _ = _tlog_counts(out / "sitl.tlog", 1)
        # what the SITL sent after the daemon's last received record (the daemon had stopped
        # reading; the SITL's tlog holds both links, so GCS-link heartbeats are in it too)
        after = _sitl_sent_after(out / "sitl.tlog", last_rx or 0)
        checks = [
            ("daemon sent == SITL received", d_sent, s_recv),
            ("SITL sent (offboard link) == daemon received + sent after it closed", s_sent, d_recv + after),
            ("daemon sent == flight.tlog outgoing records", d_sent, ft_sent),
            ("daemon received == flight.tlog incoming records", d_recv, ft_recv),
            ("SITL sent (both links) == sitl.tlog outgoing records", s_sent + s_sent_gcs, st_sent),
            ("SITL received (both links) == sitl.tlog incoming records", s_recv + s_recv_gcs, st_recv),
        ]
        for what, a, b in checks:
            good = a == b
            ok &= good
            print(f"  {what:62s} {a} vs {b} {'ok' if good else 'MISMATCH'}")
        print(f"  tracking pos_rms_3d_m {m.get('pos_rms_3d_m')}, simulated tracking {args.sim_s:g} s")
    except (OSError, KeyError, IndexError, AttributeError, ValueError) as exc:
        print(f"  accounting unavailable: {exc!r}")
        print(log[-2000:])
        ok = False
    print("  verdict", "all checks met" if ok else "NOT all checks met")
    return 0 if ok else 1
