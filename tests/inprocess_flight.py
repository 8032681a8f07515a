"""A whole demo flight in one process and in simulation time: the daemon's sans-I/O core
(:class:`offboard.daemon.DaemonCore`) wired to the SITL's sans-I/O server
(:class:`plant_sitl.server.SitlServer`) on the offboard link, with no sockets and no clock.

The daemon's time is the SITL's simulation time; each datagram is delivered at the plant step
it was produced in. Used by the soak tests (memory stays bounded over N and 2N samples) and
by ``scripts/soak_memory.py`` (tracemalloc diffs of the per-sample structures).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

from offboard.config import default_config_path, load_config

FLIGHT_SETS = ("scenario.trajectory.name=figure8", "daemon.descend_height_m=1.0",
               "daemon.takeoff_vehicle_s=2")


def soak_config(track_s: float, *extra: str):
    return load_config(default_config_path("flight.yaml"),
                       list(FLIGHT_SETS) + [f"daemon.track_vehicle_s={track_s:g}", *extra])


class InProcessFlight:
    """``core`` (the daemon) and ``srv`` (the SITL) exchanging datagrams in simulation time.

    ``make_core(cfg)`` builds the daemon core (default: ``DaemonCore(cfg)``); ``on_step`` is
    called after every plant step with the flight (e.g. to sample memory)."""

    def __init__(self, cfg, *, make_core: Optional[Callable] = None,
                 packet_log: Optional[Callable[[str, str, bytes], None]] = None):
        from offboard.daemon import DaemonCore
        from plant_sitl.server import SitlServer
        self.cfg = cfg
        self.srv = SitlServer(cfg, packet_log=packet_log)
        self.core = make_core(cfg) if make_core is not None else DaemonCore(cfg)
        self.sent_by_daemon = 0
        self.sent_by_sitl = 0

    def _to_sitl(self, datagrams) -> None:
        for d in datagrams:
            self.sent_by_daemon += 1
            self.srv.receive("offboard", d)

    def run(self, max_sim_s: float, on_step: Optional[Callable] = None) -> int:
        from offboard.replay import fire_due
        srv, core = self.srv, self.core

        def emit(_t, out):
            self._to_sitl(out)
        self._to_sitl(core.start(srv.t_s))
        while not core.done and srv.t_s < max_sim_s:
            srv.step()
            now = srv.t_s
            fire_due(core, now, emit)
            for link, d in srv.pop_out():
                if link != "offboard":
                    continue
                self.sent_by_sitl += 1
                self._to_sitl(core.on_datagram(d, now))
            if on_step is not None:
                on_step(self)
        return core.exit_code if core.done else -1

