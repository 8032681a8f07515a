"""The daemon's core against the SITL's server in one process, in simulation time (no
sockets, no clocks): a flight recorded exactly as the live adapter records it (one record
per frame, received frames stamped with the time they were handed to the core, time 0 = the
start heartbeat), for the replay tests."""

from __future__ import annotations

from pathlib import Path

from offboard.config import load_config
from offboard.daemon import DaemonCore
from offboard.replay import fire_due
from offboard.transport.tlog import TlogWriter

REPO = Path(__file__).resolve().parents[2]
EPOCH_US = 1_765_000_000_000_000


def fly_inproc(tlog_path, daemon_overrides=(), sitl_overrides=(), max_s=120.0, plant_steps=None):
    from plant_sitl.server import SitlServer
    dcfg = load_config(REPO / "configs" / "flight.yaml", list(daemon_overrides))
    scfg = load_config(REPO / "configs" / "sitl.yaml", list(sitl_overrides))
    srv = SitlServer(scfg)
    core = DaemonCore(dcfg)
    t_start = srv.t_s
    n = plant_steps or 1

    def stamp(now):
        return EPOCH_US + round(now * 1e6)

    with TlogWriter(tlog_path) as w:
        def send(now, datagrams):
            for d in datagrams:
                w.write(stamp(now), d)
                srv.receive("offboard", d)

        send(0.0, core.start(0.0))
        while not core.done and srv.t_s - t_start < max_s:
            srv.run_steps(n)
            now = srv.t_s - t_start
            for link, buf in srv.pop_out():
                if link != "offboard":
                    continue
                fire_due(core, now, send)
                w.write(stamp(now), buf)
                send(now, core.on_datagram(buf, now))
            fire_due(core, now, send)
    return core, dcfg
