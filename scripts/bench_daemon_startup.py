"""Start-up of the daemon: ``offboard run`` from process start to its first datagram (the
heartbeat it sends to the autopilot), and its resident memory then. Prints figures.

    python scripts/bench_daemon_startup.py [--repeat 7] [--python PATH_TO_PYTHON]

The daemon talks ``udpout`` to a socket of this script on 127.0.0.1 (nothing answers, so it
never flies); it is stopped after the first datagram.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time


def _rss_kb(pid: int) -> tuple[int, int]:
    fields = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            fields[k] = v.strip()
    return int(fields["VmRSS"].split()[0]), int(fields["VmHWM"].split()[0])


def once(python: str) -> tuple[float, int, int]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.settimeout(30.0)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        p = subprocess.Popen([python, "-m", "offboard", "run", "--connect", f"udpout:127.0.0.1:{port}",
                              "--out", out, "--no-plots"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        try:
            sock.recvfrom(4096)
            dt = time.perf_counter() - t0
            rss, hwm = _rss_kb(p.pid)
        finally:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            sock.close()
    return dt, rss, hwm


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--python", default=sys.executable)
    a = ap.parse_args()
    res = [once(a.python) for _ in range(a.repeat)]
    t = [r[0] for r in res]
    rss = [r[1] / 1024 for r in res]
    print(f"offboard run ({a.python}): first heartbeat after median {statistics.median(t):.3f} s "
          f"(min {min(t):.3f}, max {max(t):.3f}) over {a.repeat} starts; RSS then median "
          f"{statistics.median(rss):.1f} MB (min {min(rss):.1f}, max {max(rss):.1f}); "
          f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
