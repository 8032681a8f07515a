"""``offboard demo --proxy SPEC``: an ``offboard proxy`` subprocess between the SITL and the
daemon (SITL -> proxy -> daemon and back), with the faults of SPEC, e.g.
``loss=0.1,delay=0.02,jitter=0.005,seed=3`` (names of :class:`offboard.faults.FaultSpec`,
plus ``seed``). Times in SPEC are simulation seconds: with ``--speed K`` they are divided by K
for the proxy, which runs on the wall clock."""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

from .childproc import ReadyProcess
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


class ProxyProcess(ReadyProcess):
    name = "offboard proxy"
    ready_prefix = READY

    def __init__(self, spec: FaultSpec, seed: int, listen_port: int, to_port: int, out: Path):
        cmd = [sys.executable, "-m", "offboard.cli", "proxy",
               "--listen", f"127.0.0.1:{listen_port}", "--to", f"127.0.0.1:{to_port}",
               "--loss", repr(spec.loss), "--delay", repr(spec.delay),
               "--jitter", repr(spec.jitter), "--duplicate", repr(spec.duplicate),
               "--reorder", repr(spec.reorder), "--reorder-s", repr(spec.reorder_s),
               "--corrupt", repr(spec.corrupt), "--seed", str(seed),
               "--stats-json", str(out / "proxy.json"),
               "--exit-with-parent", str(os.getpid())]
        if spec.cut_at is not None:
            cmd += ["--cut-after", repr(spec.cut_at)]
        super().__init__(cmd, out / "proxy.log")

    def start(self, timeout_s: float = 15.0) -> str:
        return super().start(timeout_s)
