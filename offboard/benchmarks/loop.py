"""Real-time figures of the daemon's loop (``offboard bench loop``).

Starts plant-sitl in real time (``--speed 1``), flies a hover (or ``--trajectory``) for
``--track-s`` seconds and prints, over the tracking phase:

* the achieved loop rate (position samples that got a setpoint, by their receipt times)
  against the requested one, and the period jitter;
* the telemetry-to-setpoint latency p50/p99/max: from the receipt of a LOCAL_POSITION_NED
  datagram (the clock read by the endpoint right after it read the datagram from the socket)
  to the moment its SET_ATTITUDE_TARGET frame is handed to ``sendto``; also to the return of
  that ``sendto`` (on loopback the kernel may run the receiver inside it). Time the datagram
  spent queued in the kernel before the daemon woke up is not in it;
* the daemon's CPU: user + system time of this process (the daemon runs in it; plant-sitl
  is a child process and is not counted) over the tracking phase, as a fraction of one core.

Targets at 100 Hz: rate within 1 %, p50 <= 0.5 ms, p99 <= 2 ms, CPU <= 10 %.
"""

from __future__ import annotations

HELP = "the daemon's loop in real time against plant-sitl: rate, jitter, latency, CPU"

import sys
import tempfile
import time
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("--config", default=None, help="YAML configuration (default flight.yaml)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="position loop rate")
    p.add_argument("--track-s", type=float, default=10.0, help="tracking time (vehicle seconds)")
    p.add_argument("--trajectory", default="hover")
    p.add_argument("--out", default=None, help="keep the run directory here")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V",
                   help="a config override for both programs (after the bench's own), e.g. "
                        "--set daemon.attitude_rate_hz=25")


def run(args) -> int:
    from ..config import default_config_path, load_config
    from ..daemon_io import LoopStats
    from ..records import TRACK_CODE
    from ..transport.endpoint import free_udp_ports
    from ..commands.demo import Sitl, sitl_command
    from ..commands.run import fly

    config_path = Path(args.config) if args.config else default_config_path("flight.yaml")
    ov = [f"position_controller.rate_hz={args.rate_hz:g}",
          f"scenario.trajectory.name={args.trajectory}",
          f"daemon.track_vehicle_s={args.track_s:g}", "daemon.takeoff_vehicle_s=3",
          "daemon.metrics_start_s=1"] + list(args.overrides)
    ports = free_udp_ports(4)
    cfg = load_config(config_path, ov + [f"daemon.connect=udpin:127.0.0.1:{ports[1]}"])
    tmp = None if args.out else tempfile.TemporaryDirectory(prefix="offboard-bench-loop-")
    out = Path(args.out) if args.out else Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    sitl = Sitl(sitl_command(config_path, ov, ports, out, speed=1.0), out / "sitl.log")
    from .host import StealMeter
    stats = LoopStats(record_cpu=True)
    steal = StealMeter().start()
    w0 = time.monotonic()
    try:
        core, m = fly(cfg, cfg.daemon.connect, out, plots=False, quiet=True,
                      ready=lambda ep: sitl.start(), stats=stats)
    finally:
        rc = sitl.stop()
    s = stats.summary({TRACK_CODE})
    wall = time.monotonic() - w0
    steal_line = steal.line()

    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)
    rate = s.get("achieved_rate_hz")
    err = None if rate is None else (rate / args.rate_hz - 1.0) * 100.0
    print(f"offboard bench loop: plant-sitl --speed 1, {args.trajectory}, {args.track_s:g} s tracked "
          f"({s['setpoints']} setpoints), flight exit {core.exit_code}, SITL exit {rc}, {wall:.1f} s wall")
    print(f"  loop rate       {f(rate, '.2f')} Hz (requested {args.rate_hz:g} Hz, {f(err, '+.2f')} %)   target: within 1 %")
    print(f"  period          mean {f(s.get('period_mean_ms'), '.3f')} ms, jitter (std) {f(s.get('period_jitter_ms'), '.3f')} ms")
    print(f"  latency         p50 {f(s.get('latency_p50_ms'), '.3f')} ms, p99 {f(s.get('latency_p99_ms'), '.3f')} ms, "
          f"max {f(s.get('latency_max_ms'), '.3f')} ms   targets: p50 <= 0.5 ms, p99 <= 2 ms")
    print(f"                  (to the return of sendto: p50 {f(s.get('latency_incl_sendto_p50_ms'), '.3f')} ms, "
          f"p99 {f(s.get('latency_incl_sendto_p99_ms'), '.3f')} ms; on loopback the kernel may run the "
          f"receiver before sendto returns)")
    cpu = s.get("cpu_frac_one_core")
    cu = s.get("cpu_user_frac_one_core")
    print(f"  daemon CPU      {f(None if cpu is None else cpu * 100, '.1f')} % of one core "
          f"(user {f(None if cu is None else cu * 100, '.1f')} %)   target: <= 10 %")
    ep = stats.endpoint
    if ep:
        print(f"  datagrams       received {ep.get('received')} in {ep.get('read_wakeups')} socket wake-ups, "
              f"sent {ep.get('sent')} (whole flight)")
    print(f"  pos_rms_3d_m    {f(m.get('pos_rms_3d_m'), '.5f')} (telemetry, real time)")
    print(f"  {steal_line}")
    ok = (rate is not None and abs(err) <= 1.0 and s["latency_p50_ms"] <= 0.5
          and s["latency_p99_ms"] <= 2.0 and cpu is not None and cpu <= 0.10)
    print(f"  verdict         {'all targets met' if ok else 'NOT all targets met'}")
    if tmp is not None:
        tmp.cleanup()
    return 0 if core.exit_code == 0 else 1
