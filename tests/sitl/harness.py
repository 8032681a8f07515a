"""Test harness: a companion-side MAVLink endpoint wired to a sans-I/O SitlServer, all in
simulation time (no sockets, no clocks), so the tests are deterministic and fast."""

from __future__ import annotations

import math
from pathlib import Path

from offboard.config import load_config
from offboard.transport.codec import MavCodec
from plant_sitl.server import SitlServer

REPO = Path(__file__).resolve().parents[2]
SITL_YAML = REPO / "configs" / "sitl.yaml"
NAN = float("nan")


def sitl_config(*overrides: str):
    return load_config(SITL_YAML, list(overrides))


class Rx:
    """A received message with the simulation time it was produced at."""
    __slots__ = ("t", "link", "msg")

    def __init__(self, t, link, msg):
        self.t, self.link, self.msg = t, link, msg

    @property
    def type(self):
        return self.msg.get_type()


class Harness:
    def __init__(self, cfg=None, sysid: int = 245, compid: int = 191, keep=None):
        self.cfg = cfg or sitl_config()
        self.srv = SitlServer(self.cfg)
        self.cli = {"offboard": MavCodec(sysid, compid), "gcs": MavCodec(255, 190)}
        self.mav = self.cli["offboard"].mav
        self.rx: list[Rx] = []
        self.keep = keep                # None = keep every message; else a set of type names
        self.last = {}

    @property
    def t(self) -> float:
        return self.srv.t_s

    @property
    def ms(self) -> int:
        return self.srv.time_boot_ms

    def send(self, msg, link: str = "offboard") -> None:
        self.srv.receive(link, self.cli[link].encode(msg))
        self.drain()

    def send_raw(self, data: bytes, link: str = "offboard") -> None:
        self.srv.receive(link, data)
        self.drain()

    def drain(self) -> None:
        t = self.srv.t_s
        for link, buf in self.srv.pop_out():
            for m in self.cli[link].decode(buf):
                name = m.get_type()
                self.last[(link, name)] = m
                if self.keep is None or name in self.keep:
                    self.rx.append(Rx(t, link, m))

    def run(self, until_s: float, every_s: float = 0.02, each=None) -> None:
        """Advance to ``until_s``; call ``each(self)`` every ``every_s`` of simulation time."""
        n = max(1, int(round(every_s * self.cfg.sim.plant_rate_hz)))
        while self.srv.t_s < until_s - 1e-9:
            self.srv.run_steps(n)
            self.drain()
            if each is not None:
                each(self)

    # ---------------------------------------------------------------- companion messages
    def cmd(self, command, *params, target=(1, 1), link="offboard"):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.cli[link].mav.command_long_encode(target[0], target[1], command, 0, *p), link)

    def arm(self, force=False):
        self.cmd(400, 1.0, 21196.0 if force else NAN, NAN, NAN, NAN, NAN, NAN)

    def disarm(self, force=False):
        self.cmd(400, 0.0, 21196.0 if force else NAN, NAN, NAN, NAN, NAN, NAN)

    def set_mode(self, main, sub=0, base=1):
        self.cmd(176, float(base), float(main), float(sub), NAN, NAN, NAN, NAN)

    def attitude(self, thrust, q=(1.0, 0.0, 0.0, 0.0), mask=0b111, stamp=None):
        self.send(self.mav.set_attitude_target_encode(self.ms if stamp is None else stamp, 1, 1,
                                                      mask, q, 0.0, 0.0, 0.0, thrust))

    def hover_thrust(self, z_ref_up_m: float) -> float:
        """A companion's simple altitude hold on the telemetry it receives."""
        lpn = self.last.get(("offboard", "LOCAL_POSITION_NED"))
        if lpn is None:
            return 0.5
        up, vup = -lpn.z, -lpn.vz
        return max(0.0, min(1.0, 0.5 + 0.08 * (z_ref_up_m - up) - 0.12 * vup))

    # ---------------------------------------------------------------- queries
    def of(self, name, link="offboard", since=-math.inf):
        return [r for r in self.rx if r.type == name and r.link == link and r.t >= since]

    def acks(self, since=-math.inf, link="offboard"):
        return [(r.msg.command, r.msg.result, r.msg.target_system, r.msg.target_component)
                for r in self.of("COMMAND_ACK", link, since)]

    def heartbeats(self, since=-math.inf, link="offboard"):
        return [(r.t, r.msg.base_mode, r.msg.custom_mode, r.msg.system_status)
                for r in self.of("HEARTBEAT", link, since)]

    def texts(self, since=-math.inf):
        return [(r.t, r.msg.text) for r in self.of("STATUSTEXT", since=since)]
