"""Real-time behaviour of ``plant-sitl`` (``offboard bench sitl``).

Starts ``plant-sitl`` as a subprocess on free loopback ports, flies it from this process (a
companion streaming SET_ATTITUDE_TARGET at 50 Hz with a simple altitude hold, arm, OFFBOARD),
optionally with a busy-loop process keeping the other core loaded, and prints:

* real time: simulation time against wall time over the run (drift at the end and the worst
  deviation seen in the vehicle's time_boot_ms against the wall clock), overruns, and the
  SITL's CPU use as a fraction of one core (its own process time over its run);
* ``--speed K``: the speed factor achieved;
* the vehicle's cost per plant step in this process, hovering on the same config: the Python
  vehicle's ``step()`` against the compiled one's ``advance(n)`` in the segments the server
  gives it (one attitude-law period) and in long runs (``--no-steps``: skip).
"""

from __future__ import annotations

HELP = "plant-sitl real-time drift, CPU use, and --speed factor (subprocess + UDP companion)"

import json
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def add_arguments(p) -> None:
    p.add_argument("--config", default=None, help="SITL config (default: bundled sitl.yaml)")
    p.add_argument("--duration", type=float, default=60.0, help="real-time run, wall seconds")
    p.add_argument("--speed", type=float, default=10.0, help="speed factor to check")
    p.add_argument("--speed-duration", type=float, default=10.0, help="wall seconds of that run")
    p.add_argument("--no-busy", action="store_true", help="do not load the other core")
    p.add_argument("--no-steps", action="store_true", help="skip the per-step cost figures")


def _start(config, speed, log_dir):
    from offboard.commands.demo import sitl_command
    from offboard.config import default_config_path
    from offboard.transport.endpoint import free_udp_ports
    ports = free_udp_ports(4)
    cmd = sitl_command(config or default_config_path("sitl.yaml"), ["sitl.status_every_s=0"], ports,
                       log_dir, speed=speed)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", ports[1]))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline().strip()
    if not line.startswith("plant-sitl ready"):
        proc.kill()
        raise RuntimeError(f"plant-sitl did not start: {line} {proc.stderr.read()}")
    physics = line.rpartition("physics=")[2] or "?"
    return proc, sock, ("127.0.0.1", ports[0]), physics


def _fly(sock, sitl_addr, wall_s: float, speed: float) -> dict:
    """Companion loop: 50 Hz (wall) attitude setpoints with an altitude hold at 2 m."""
    from offboard.transport.codec import MavCodec
    codec = MavCodec(245, 191)
    mav = codec.mav
    nan = float("nan")
    t0 = time.monotonic()
    next_sp = t0
    armed_sent = False
    up = vup = 0.0
    samples = []            # (wall since start, vehicle time s)
    boot_ms = 0
    while True:
        now = time.monotonic()
        if now - t0 >= wall_s:
            break
        r, _, _ = select.select([sock], [], [], max(0.0, min(0.005, next_sp - now)))
        if r:
            while True:
                try:
                    data = sock.recv(65536, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    break
                for m in codec.decode(data):
                    t = m.get_type()
                    if t == "ATTITUDE":
                        boot_ms = m.time_boot_ms
                        samples.append((time.monotonic() - t0, m.time_boot_ms / 1e3))
                    elif t == "LOCAL_POSITION_NED":
                        up, vup = -m.z, -m.vz
        now = time.monotonic()
        if now >= next_sp:
            next_sp += 0.02
            thrust = max(0.0, min(1.0, 0.5 + 0.08 * (2.0 - up) - 0.12 * vup))
            sock.sendto(codec.encode(mav.set_attitude_target_encode(boot_ms, 1, 1, 7, [1, 0, 0, 0],
                                                                    0, 0, 0, thrust)), sitl_addr)
            if not armed_sent and boot_ms >= 5000:
                for msg in (mav.command_long_encode(1, 1, 400, 0, 1, nan, nan, nan, nan, nan, nan),
                            mav.command_long_encode(1, 1, 176, 0, 129, 6, 0, nan, nan, nan, nan)):
                    sock.sendto(codec.encode(msg), sitl_addr)
                armed_sent = True
    return {"samples": samples, "up_m": up}


def _run_one(config, speed, wall_s, busy: bool) -> dict:
    from .host import StealMeter
    with tempfile.TemporaryDirectory() as d:
        burner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if busy else None
        try:
            proc, sock, addr, physics = _start(config, speed, Path(d))
            try:
                steal = StealMeter().start()
                fly = _fly(sock, addr, wall_s, speed)
                steal_line = steal.line()
            finally:
                proc.send_signal(signal.SIGINT)
                out, err = proc.communicate(timeout=30)
                sock.close()
        finally:
            if burner is not None:
                burner.kill()
                burner.wait()
        m = json.loads((Path(d) / "sitl_metrics.json").read_text())
    s = fly["samples"]
    # worst deviation of the vehicle clock from speed x wall, after the first sample
    w0, v0 = s[0] if s else (0.0, 0.0)
    dev = max((abs((v - v0) - speed * (w - w0)) for w, v in s), default=0.0)
    return {"timing": m["timing"], "max_clock_deviation_s": dev,
            "span_wall_s": (s[-1][0] - s[0][0]) if s else 0.0, "up_m": fly["up_m"],
            "max_altitude_m": m["max_altitude_m"], "armed_flight_s": m["flight_time_s"],
            "steal_line": steal_line, "physics": physics}


def _step_costs(config) -> str:
    """us per plant step of the SITL's vehicle, Python and compiled, hovering (best of 5)."""
    from offboard.config import default_config_path, load_config
    from offboard.control import AttitudeThrustCmd
    from plant_sitl.vehicle import VehicleSim
    from plant_sitl.vehicle_jit import AVAILABLE, JitVehicleSim
    cfg = load_config(config or default_config_path("sitl.yaml"))
    hover = cfg.plant.weight_n
    n_steps = 4000

    def best(v, n):
        v.set_attitude(AttitudeThrustCmd(0.02, -0.01, 0.3, 1.02 * hover, 0.0))
        adv = getattr(v, "advance", None)
        ts = []
        for _ in range(5):
            t = time.perf_counter()
            if adv is None:
                for _ in range(n_steps):
                    v.step()
            else:
                for _ in range(n_steps // n):
                    adv(n)
            ts.append(time.perf_counter() - t)
        return 1e6 * min(ts) / n_steps
    py = VehicleSim(cfg)
    out = f"vehicle per plant step ({cfg.attitude_controller.law} law): python {best(py, 1):.2f} us"
    if AVAILABLE:
        jit = JitVehicleSim(cfg)
        out += (f", compiled {best(jit, jit.att_every):.2f} us in segments of {jit.att_every} "
                f"steps, {best(jit, 1000):.2f} us in runs of 1000")
    return out


def run(args) -> int:
    busy = not args.no_busy
    r = _run_one(args.config, 1.0, args.duration, busy)
    t = r["timing"]
    drift = abs(t["sim_s"] - t["wall_s"]) / t["wall_s"]
    print(f"plant-sitl real time, {args.duration:.0f} s wall, other core {'busy' if busy else 'idle'}, "
          f"physics {r['physics']}:")
    print(f"  sim {t['sim_s']:.3f} s / wall {t['wall_s']:.3f} s -> drift {100 * drift:.3f} % "
          f"(criterion <= 1 %)")
    print(f"  worst vehicle-clock deviation from wall: {1e3 * r['max_clock_deviation_s']:.1f} ms over "
          f"{r['span_wall_s']:.1f} s ({100 * r['max_clock_deviation_s'] / max(r['span_wall_s'], 1e-9):.3f} %)")
    print(f"  CPU {100 * t['cpu_fraction_of_one_core']:.1f} % of one core (criterion <= 10 %); "
          f"overruns {t['overruns']}, rebases {t['rebases']}, wake-ups {t['wakeups']}; "
          f"{1e3 * t['cpu_s'] / max(t['sim_s'], 1e-9):.1f} ms CPU per simulated s")
    print(f"  flew: max altitude {r['max_altitude_m']:.2f} m, airborne {r['armed_flight_s']:.1f} s")
    print(f"  {r['steal_line']}")
    r2 = _run_one(args.config, args.speed, args.speed_duration, busy)
    t2 = r2["timing"]
    print(f"plant-sitl --speed {args.speed:g}, {args.speed_duration:.0f} s wall: achieved "
          f"{t2['speed_achieved']:.2f}x (criterion >= {0.8 * args.speed:g}x), CPU "
          f"{100 * t2['cpu_fraction_of_one_core']:.1f} % ({1e3 * t2['cpu_s'] / max(t2['sim_s'], 1e-9):.1f} ms "
          f"per simulated s), overruns {t2['overruns']}, rebases {t2['rebases']}, physics {r2['physics']}")
    print(f"  {r2['steal_line']}")
    if not args.no_steps:
        print(_step_costs(args.config))
    return 0
