"""The daemon over a serial link: ``offboard run --connect /dev/pts/N:BAUD`` against the fake
PX4 on the other end of a pseudo-terminal (pyserial opens the pty like a USB CDC port). It
must find the autopilot, ask for its streams, stream setpoints and switch to OFFBOARD through
the byte stream, then leave on SIGTERM. Bounded: about 3 s of wall time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from .fake_px4 import OFFBOARD, FakePx4

REPO = Path(__file__).resolve().parents[2]


def test_daemon_flies_its_link_over_a_serial_port(tmp_path):
    master, slave = os.openpty()
    os.set_blocking(master, False)
    dev = os.ttyname(slave)
    fake = FakePx4(arm_refused_s=0.0)
    cmd = [sys.executable, "-m", "offboard.cli", "run", "--connect", f"{dev}:921600", "--no-arm",
           "--no-plots", "--out", str(tmp_path / "run"), "--set", "daemon.prime_vehicle_s=0.5",
           "--set", "daemon.arm_timeout_s=20"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        t_end = time.monotonic() + 30.0
        next_step = time.monotonic()
        while time.monotonic() < t_end and proc.poll() is None:
            now = time.monotonic()
            if now >= next_step:                      # the vehicle at 100 Hz (its own time)
                next_step += fake.dt
                for frame in fake.step():
                    os.write(master, frame)
            try:
                data = os.read(master, 65536)
            except BlockingIOError:
                data = b""
            for frame in fake.receive(data):
                os.write(master, frame)
            if fake.mode == OFFBOARD and len(fake.setpoints) > 100:
                break
            time.sleep(0.002)
        assert proc.poll() is None, proc.communicate()[0]
        assert fake.mode == OFFBOARD and len(fake.setpoints) > 100
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 7, out                 # a signal: not a success
    assert "OFFBOARD confirmed by heartbeat" in out and "SIGTERM" in out
    cmds = [c for _, c, *_ in fake.commands]
    assert 511 in cmds and 176 in cmds               # SET_MESSAGE_INTERVAL, DO_SET_MODE
    assert 400 not in cmds                           # --no-arm: the daemon never arms
    tbs = [tb for tb, *_ in fake.setpoints]
    assert tbs == sorted(tbs)                        # every setpoint stamped, in order
    assert (tmp_path / "run" / "flight.tlog").stat().st_size > 1000
