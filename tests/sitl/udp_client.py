"""A pymavlink client for a running ``plant-sitl`` over loopback, in simulation time.

Every received message is stored with the simulation time it carries (time_boot_ms /
time_usec) or, for messages without one, the latest such time seen before it. In lockstep the
client answers each LOCAL_POSITION_NED with a setpoint stamped with that sample's
time_boot_ms (what the daemon does); ``before_setpoint`` hooks send commands ahead of the
setpoint, so they reach the SITL while it is waiting (deterministic).
"""

from __future__ import annotations

import math
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from pymavlink import mavutil

from offboard.transport.endpoint import free_udp_ports

REPO = Path(__file__).resolve().parents[2]
NAN = float("nan")
READY = re.compile(r"plant-sitl ready: sysid=(\d+) offboard=([\d.]+):(\d+)->([\d.]+):(\d+) "
                   r"gcs=([\d.]+):(\d+)->([\d.]+):(\d+)")


class SitlProcess:
    def __init__(self, *args: str, log_dir=None, config=None):
        self.ports = free_udp_ports(4)
        a, b, c, d = self.ports
        cmd = [sys.executable, "-m", "plant_sitl", "--config", str(config or REPO / "configs" / "sitl.yaml"),
               "--set", f"sitl.offboard_local_port={a}", "--set", f"sitl.offboard_remote_port={b}",
               "--set", f"sitl.gcs_local_port={c}", "--set", f"sitl.gcs_remote_port={d}",
               "--set", "sitl.status_every_s=0", *args]
        if log_dir is not None:
            cmd += ["--log-dir", str(log_dir)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     cwd=str(REPO), env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.ready = self._read_ready()
        m = READY.match(self.ready)
        assert m, self.ready
        self.offboard_local = (m.group(2), int(m.group(3)))
        self.gcs_local = (m.group(6), int(m.group(7)))
        self.out = ""
        self.err = ""

    def _read_ready(self, timeout=30.0) -> str:
        r, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not r:
            self.proc.kill()
            raise TimeoutError("plant-sitl printed no ready line in 30 s")
        return self.proc.stdout.readline().strip()

    def stop(self, sig=signal.SIGINT, timeout=20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        self.out, self.err = out, err
        return self.proc.returncode


class Client:
    def __init__(self, port: int, sitl_addr, sysid=245, compid=191):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="common")
        # a large receive buffer: a client slowed down by a loaded machine lags, it does not lose
        import socket
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sitl_addr = sitl_addr
        self.rx: list[tuple[float, object]] = []     # (sim time s, msg)
        self.t = -1.0                                # no timestamped message seen yet
        self.sent = 0
        self.stream = None          # callable(client, lpn) -> thrust, or None
        self.before_setpoint: list = []
        self.last_stamp = None
        self.lpn = None

    # ------------------------------------------------------------------ sending
    def send(self, msg) -> None:
        self.conn.mav.send(msg)
        self.sent += 1

    def send_raw(self, data: bytes) -> None:
        self.conn.port.sendto(data, self.sitl_addr)
        self.sent += 1

    def cmd(self, command, *params, target=(1, 1)):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.conn.mav.command_long_encode(target[0], target[1], command, 0, *p))

    def arm(self):
        self.cmd(400, 1.0, NAN, NAN, NAN, NAN, NAN, NAN)

    def set_mode(self, main, sub=0, base=1):
        self.cmd(176, float(base), float(main), float(sub), NAN, NAN, NAN, NAN)

    # ------------------------------------------------------------------ receiving
    def pump(self, timeout=0.05) -> int:
        n = 0
        r, _, _ = select.select([self.conn.port], [], [], timeout)
        if not r:
            return 0
        while True:
            m = self.conn.recv_msg()
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                continue
            n += 1
            if hasattr(m, "time_boot_ms"):
                self.t = m.time_boot_ms / 1e3
            elif hasattr(m, "time_usec") and m.get_type() in ("HIGHRES_IMU", "ODOMETRY", "ALTITUDE"):
                self.t = m.time_usec / 1e6
            if self.t >= 0.0:
                self.rx.append((self.t, m))
            if m.get_type() == "LOCAL_POSITION_NED":
                self.lpn = m
                if self.stream is not None:
                    for hook in self.before_setpoint:
                        hook(self, m)
                    thrust = self.stream(self, m)
                    self.send(self.conn.mav.set_attitude_target_encode(
                        m.time_boot_ms, 1, 1, 0b111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust))
                    self.last_stamp = m.time_boot_ms / 1e3
        return n

    def until(self, pred, wall_timeout=20.0, what="condition"):
        t_end = time.monotonic() + wall_timeout
        while time.monotonic() < t_end:
            self.pump()
            if pred(self):
                return
        raise TimeoutError(f"{what} not met within {wall_timeout} s wall (sim t={self.t:.2f})")

    def wait_sim(self, t_s, wall_timeout=30.0):
        self.until(lambda c: c.t >= t_s, wall_timeout, f"sim time {t_s}")

    def of(self, name, t0=-math.inf, t1=math.inf):
        return [(t, m) for t, m in self.rx if m.get_type() == name and t0 <= t < t1]

    def acks_since(self, i0):
        return [(m.command, m.result, m.target_system, m.target_component)
                for t, m in self.rx[i0:] if m.get_type() == "COMMAND_ACK"]

    def next_heartbeat(self, after_t):
        self.until(lambda c: any(t > after_t for t, _ in c.of("HEARTBEAT")), what="heartbeat")
        return next(m for t, m in self.of("HEARTBEAT") if t > after_t)


def hover(z_up_ref):
    def law(c, lpn):
        up, vup = -lpn.z, -lpn.vz
        return max(0.0, min(1.0, 0.5 + 0.08 * (z_up_ref - up) - 0.12 * vup))
    return law
