"""``offboard demo --proxy SPEC``: an ``offboard proxy`` subprocess between the SITL and the
daemon (SITL -> proxy -> daemon and back), with the faults of SPEC, e.g.
``loss=0.1,delay=0.02,jitter=0.005,seed=3`` (names of :class:`offboard.faults.FaultSpec`,
plus ``seed``). Times in SPEC are simulation seconds: with ``--speed K`` they are divided by K
for the proxy, which runs on the wall clock."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from .faults import FaultSpec

READY = "offboard proxy: listening on"


def parse_proxy_spec(text: str) -> tuple[FaultSpec, int]:
    parts = [p for p in (s.strip() for s in text.split(",")) if p]
    seed = 0
    rest = []
    for p in parts:
        k, _, v = p.partition("=")
        if k.strip() == "seed":
            try:
                seed = int(v)
            except ValueError:
                raise ValueError(f"proxy spec {p!r}: seed is an integer") from None
        else:
            rest.append(p)
    return FaultSpec.parse(",".join(rest)), seed


def wall_spec(spec: FaultSpec, speed: float) -> FaultSpec:
    """The spec in wall seconds for a simulation running ``speed`` times real time."""
    k = 1.0 / speed
    return replace(spec, delay=spec.delay * k, jitter=spec.jitter * k, reorder_s=spec.reorder_s * k,
                   cut_at=None if spec.cut_at is None else spec.cut_at * k)


class ProxyProcess:
    def __init__(self, spec: FaultSpec, seed: int, listen_port: int, to_port: int, out: Path):
        self.cmd = [sys.executable, "-m", "offboard.cli", "proxy",
                    "--listen", f"127.0.0.1:{listen_port}", "--to", f"127.0.0.1:{to_port}",
                    "--loss", repr(spec.loss), "--delay", repr(spec.delay),
                    "--jitter", repr(spec.jitter), "--duplicate", repr(spec.duplicate),
                    "--reorder", repr(spec.reorder), "--reorder-s", repr(spec.reorder_s),
                    "--corrupt", repr(spec.corrupt), "--seed", str(seed),
                    "--stats-json", str(out / "proxy.json"),
                    "--exit-with-parent", str(os.getpid())]
        if spec.cut_at is not None:
            self.cmd += ["--cut-after", repr(spec.cut_at)]
        self.log_path = out / "proxy.log"
        self.proc = None
        self.line = None

    def start(self, timeout_s: float = 15.0) -> str:
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            for line in self.log_path.read_text(errors="replace").splitlines():
                if line.startswith(READY):
                    self.line = line
                    return line
            if self.proc.poll() is not None:
                raise RuntimeError(f"offboard proxy exited with {self.proc.returncode}: "
                                   f"{self.log_path.read_text()[-1000:]}")
            time.sleep(0.02)
        self.stop()
        raise RuntimeError(f"offboard proxy was not ready within {timeout_s:g} s")

    def stop(self, timeout_s: float = 10.0):
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode
