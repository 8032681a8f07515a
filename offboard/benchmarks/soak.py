"""Soak (``offboard bench soak``): a long demo flight on a repeating trajectory, watching the
resident memory of both processes and checking that every packet is accounted for.

Not part of CI (an hour of simulated flight takes a while; ``--sim-s`` shortens it). It runs
``offboard demo`` (lockstep by default) as a child process and samples VmRSS of the demo (the
daemon) and of its SITL every ``--sample-s`` wall seconds.

Accounting. The demo shuts down in an order that leaves nothing in flight: when the daemon is
done (landed, disarmed) it stops sending and keeps reading; the SITL is interrupted, stops
stepping and streaming, reads what is still queued on its sockets, and closes them; the
daemon, seeing the SITL's socket closed, reads its own receive queue empty and only then
closes. Each side then reports, per socket, the datagrams it sent (accepted by sendto), the
datagrams it received and the kernel's drop count for that socket (/proc/net/udp). The checks
are exact equalities, per direction:

* daemon -> SITL: daemon sent == flight.tlog outgoing records == SITL received (offboard link)
  + SITL socket drops + daemon datagrams sent after the SITL's socket closed; SITL received
  on each link == that link's tlog (sitl-offboard.tlog, sitl-gcs.tlog) incoming records; and
  record by record, the SITL's offboard incoming records are the daemon's outgoing ones, in
  order;
* SITL -> daemon: SITL frames encoded on each link == that link's tlog outgoing records ==
  datagrams accepted by its sendto on that link; SITL sent (offboard link) == daemon received
  + daemon socket drops; daemon received == flight.tlog incoming records; and record by
  record, the daemon's incoming records are, in order, sitl-offboard.tlog's outgoing ones less
  exactly the dropped ones.

RSS growth is measured from the end of the warm-up (the first 20 % of the samples: start-up,
take-off) to the last sample while both processes run the flight (before the SITL stops),
and, separately, to the largest sample of the whole run (the daemon's end-of-run records).
"""

from __future__ import annotations

HELP = "soak: long demo flight, RSS growth of both processes, packet accounting (not CI)"

import json
import os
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


def _split(path: Path, own: tuple[int, int]):
    """(records sent by ``own`` = (sysid, compid), records received) of a tlog, as iterators."""
    from offboard.transport.tlog import read_tlog

    def src(pkt):
        # MAVLink 2: sysid, compid at bytes 5, 6; MAVLink 1: 3, 4
        return (pkt[5], pkt[6]) if pkt[0] == 0xFD else (pkt[3], pkt[4])

    def records(sent: bool):
        return lambda: (pkt for _, pkt in read_tlog(path) if (src(pkt) == own) == sent)
    return records(True), records(False)


def _count(it) -> int:
    return sum(1 for _ in it)


def _subsequence(sub, full) -> tuple[int, int, int]:
    """Embed ``sub`` in ``full`` in order, byte for byte (greedy): (matched, unmatched in
    ``sub``, left over in ``full``). Every record of ``sub`` is in ``full`` iff unmatched == 0."""
    matched = left = 0
    it = iter(sub)
    want = next(it, None)
    for rec in full:
        if want is not None and rec == want:
            matched += 1
            want = next(it, None)
        else:
            left += 1
    unmatched = 0 if want is None else 1 + _count(it)
    return matched, unmatched, left


def _rss_window(s: list[tuple[float, int]], t_end: float | None):
    """(start of the measured window, last sample in it, peak after warm-up), in kB."""
    w = s[max(1, len(s) // 5):]
    flight = [x for x in w if t_end is None or x[0] <= t_end] or w[:1]
    return w[0][1], flight[-1][1], max(v for _, v in w)


def run(args) -> int:
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="soak-"))
    sets = ["scenario.trajectory.name=figure8", f"daemon.track_vehicle_s={args.sim_s:g}",
            # the figure-8 starts at its centre: no long descent from the helix's top
            "daemon.descend_height_m=1.0"]
    cmd = [sys.executable, "-m", "offboard", "demo", "--out", str(out), "--no-plots", "--quiet"]
    cmd += ["--speed", str(args.speed)] if args.speed else ["--lockstep"]
    cmd += [arg for s in sets for arg in ("--set", s)]
    print("offboard bench soak:", " ".join(cmd[2:]))
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    samples: dict[str, list[tuple[float, int]]] = {"daemon": [], "sitl": []}
    sitl_pid = None
    sitl_last_seen = None           # the last sample while the SITL ran (end of the flight)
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
                sitl_last_seen = now
    log = proc.stdout.read()
    wall = time.monotonic() - t0
    print(f"  demo exit {proc.returncode}, {wall:.1f} s wall, run directory {out}")
    ok = proc.returncode == 0
    for name, smp in samples.items():
        if len(smp) < 3:
            print(f"  {name:6s} RSS: too few samples")
            ok = False
            continue
        w0, w1, peak = _rss_window(smp, sitl_last_seen)
        growth_mb = (w1 - w0) / 1024.0
        peak_mb = (peak - w0) / 1024.0
        good = growth_mb <= args.rss_limit_mb and peak_mb <= args.rss_limit_mb
        ok &= good
        print(f"  {name:6s} RSS: after warm-up {w0 / 1024:.1f} MB, end of flight {w1 / 1024:.1f} MB, "
              f"growth {growth_mb:+.2f} MB; largest after warm-up {peak / 1024:.1f} MB "
              f"({peak_mb:+.2f} MB); limit {args.rss_limit_mb:g} MB {'ok' if good else 'OVER'}")
    try:
        info, checks = accounting_checks(out)
        print(f"  shutdown: SITL socket closed before the daemon's: {info['peer_closed_before_ours']}, "
              f"daemon queue left {info['queue_left']}, daemon sent after the SITL closed "
              f"{info['sent_after_peer_closed']}, kernel drops daemon {info['daemon_drops']} / "
              f"SITL {info['sitl_drops']}")
        if info["daemon_drops"] is None or info["sitl_drops"] is None:
            print("  (kernel drop counts unavailable on this system: taken as 0)")
        for what, a, b in checks:
            if a is None:
                print(f"  {what}")
                continue
            good = a == b
            ok &= good
            print(f"    {what:82s} {a} vs {b} {'ok' if good else 'MISMATCH'}")
        m = info["metrics"]
        print(f"  tracking pos_rms_3d_m {m.get('pos_rms_3d_m')} (telemetry), "
              f"{(m.get('ground_truth') or {}).get('pos_rms_3d_m')} (ground truth), "
              f"simulated tracking {args.sim_s:g} s")
    except (OSError, KeyError, IndexError, AttributeError, ValueError, TypeError) as exc:
        print(f"  accounting unavailable: {exc!r}")
        print(log[-2000:])
        ok = False
    print("  verdict", "all checks met" if ok else "NOT all checks met")
    return 0 if ok else 1


def accounting_checks(out: Path) -> tuple[dict, list]:
    """The packet accounting of a demo run directory: (facts, [(what, a, b), ...]); a check
    holds iff a == b (rows with a None are headings)."""
    from offboard.config import load_config
    m = json.loads((out / "metrics.json").read_text())
    sm = json.loads((out / "sitl_metrics.json").read_text())
    cfg = load_config(out / "config.yaml")
    ep = m["loop"]["endpoint"]
    d_own = (cfg.daemon.source_system, cfg.daemon.source_component)
    s_own = (cfg.sitl.sysid, cfg.sitl.compid)
    s_ep = sm["timing"]["endpoints"]
    s_off, s_gcs = s_ep["offboard"], s_ep["gcs"]
    links = sm["links"]
    s_encoded = links["offboard"]["sent_frames"] + links["gcs"]["sent_frames"]
    d_sent_tlog, d_recv_tlog = _split(out / "flight.tlog", d_own)
    s_sent_tlog, s_recv_tlog = _split(out / "sitl-offboard.tlog", s_own)
    g_sent_tlog, g_recv_tlog = _split(out / "sitl-gcs.tlog", s_own)
    d_drops = ep.get("kernel_drops")
    s_drops = s_off.get("kernel_drops")
    info = {"peer_closed_before_ours": ep.get("peer_closed_before_ours"),
            "queue_left": ep.get("queue_left"), "sent_after_peer_closed": ep.get("sent_after_peer_closed"),
            "daemon_drops": d_drops, "sitl_drops": s_drops, "metrics": m}
    m1, u1, _ = _subsequence(s_recv_tlog(), d_sent_tlog())
    m2, u2, l2 = _subsequence(d_recv_tlog(), s_sent_tlog())
    checks = [
        ("daemon -> SITL", None, None),
        ("daemon sent == flight.tlog outgoing records", ep["sent"], _count(d_sent_tlog())),
        ("daemon sent == SITL received (offboard) + SITL drops + sent after SITL closed",
         ep["sent"], s_off["received"] + (s_drops or 0) + (ep.get("sent_after_peer_closed") or 0)),
        ("SITL received (offboard) == sitl-offboard.tlog incoming records", s_off["received"],
         _count(s_recv_tlog())),
        ("SITL received (GCS) == sitl-gcs.tlog incoming records", s_gcs["received"], _count(g_recv_tlog())),
        ("sitl-offboard.tlog incoming records found in order in flight.tlog outgoing", m1 + u1, m1),
        ("SITL -> daemon", None, None),
        ("SITL frames encoded (offboard) == sitl-offboard.tlog outgoing records",
         links["offboard"]["sent_frames"], _count(s_sent_tlog())),
        ("SITL frames encoded (GCS) == sitl-gcs.tlog outgoing records", links["gcs"]["sent_frames"],
         _count(g_sent_tlog())),
        ("SITL frames encoded (both links) == datagrams to sendto (both links)", s_encoded,
         s_off["sent"] + s_gcs["sent"]),
        ("SITL sent (offboard) == daemon received + daemon drops", s_off["sent"],
         ep["received"] + (d_drops or 0)),
        ("daemon received == flight.tlog incoming records", ep["received"], _count(d_recv_tlog())),
        ("flight.tlog incoming records found in order in sitl-offboard.tlog outgoing", m2 + u2, m2),
        ("sitl-offboard.tlog outgoing records not received == daemon drops", l2, d_drops or 0),
    ]
    return info, checks
