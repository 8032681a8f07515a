"""pymavlink's own log tools read the SITL's tlogs: mavlogdump, mavflightmodes, mavloss at 0 %
on each link's tlog, mavgpslock with a fix.

A short SITL flight made here, in lockstep (the client answers every position sample), over
loopback: boot, arm and OFFBOARD at 5 s, hover at 1.5 m, NAV_LAND at 8 s, to 11 s of
simulation time; a ground station on the GCS link from the start. Self-contained (the
interop suite's MAVSDK fixtures are not needed). The tools are the scripts pymavlink installs
beside the interpreter (``mavlogdump.py`` ...), run as a user runs them.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.sitl.udp_client import NAN, Client, SitlProcess, hover

BIN = Path(sys.executable).parent
T_ARM, T_LAND, T_END = 5.0, 8.0, 11.0


def _tool(name: str, *args: str) -> str:
    script = BIN / name
    assert script.is_file(), f"{script}: pymavlink's log tools are installed with pymavlink"
    r = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


@pytest.fixture(scope="module")
def tlogs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logtools")
    p = SitlProcess("--lockstep", log_dir=d)
    c = Client(p.ports[1], p.offboard_local)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p.ports[3]}", source_system=255,
                                     source_component=190, dialect="common")
    done = set()

    def commands(c, lpn):
        # ride ahead of the setpoint that releases the SITL: deterministic arrival
        if lpn.time_boot_ms >= T_ARM * 1000 and "arm" not in done:
            c.arm()
            c.set_mode(6, 0, base=129)
            done.add("arm")
        if lpn.time_boot_ms >= T_LAND * 1000 and "land" not in done:
            c.cmd(21, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
            done.add("land")
    try:
        gcs.port.sendto(gcs.mav.heartbeat_encode(6, 8, 0, 0, 0, 3).pack(gcs.mav), p.gcs_local)
        c.until(lambda c: c.t >= 0.2, what="sim 0.2 s")
        c.before_setpoint.append(commands)
        c.stream = hover(1.5)
        c.until(lambda c: c.lpn is not None and c.lpn.time_boot_ms >= T_END * 1000,
                wall_timeout=90, what=f"sim {T_END} s")
    finally:
        rc = p.stop()
        gcs.close()
    assert rc == 0, p.err
    assert {"arm", "land"} <= done
    return d


def _loss(out: str):
    total = re.search(r"^Total: (\d+) packets, (\d+) lost ([\d.]+)%", out, re.M)
    assert total, out
    vehicle = re.search(r"^\s+1\s+1\s+(\d+)\s+(\d+)\s+([\d.]+)%", out, re.M)
    assert vehicle, out
    return int(total.group(1)), int(total.group(2)), float(total.group(3)), int(vehicle.group(2))


def _count_id(path: Path, msgid: int) -> int:
    from offboard.transport.tlog import read_tlog
    return sum(1 for _, pkt in read_tlog(path) if pkt[0] == 0xFD and pkt[7] | pkt[8] << 8 | pkt[9] << 16 == msgid)


@pytest.mark.parametrize("link", ["offboard", "gcs"])
def test_mavloss_reports_no_loss_on_each_link(tlogs, link):
    path = tlogs / f"sitl-{link}.tlog"
    # with a dialect that has every message PX4 sends (CURRENT_MODE, 436, is in pymavlink's
    # "development" dialect only): 0 %
    packets, lost, pct, vehicle_lost = _loss(_tool("mavloss.py", "--dialect", "development", str(path)))
    assert packets > (3000 if link == "offboard" else 1000) and lost == vehicle_lost == 0 and pct == 0.0
    # with its default dialect (ardupilotmega) a frame it cannot decode looks like a gap in
    # the sequence: exactly the CURRENT_MODE frames, nothing else (genuine PX4 alike: 0.8 %
    # on the shared recording, which carries five ids pymavlink 2.4.50 lacks)
    n436 = _count_id(path, 436)
    assert n436 >= 2
    _, lost, _, vehicle_lost = _loss(_tool("mavloss.py", str(path)))
    assert lost == vehicle_lost == n436


def test_mavlogdump_reads_gps_and_position(tlogs):
    out = _tool("mavlogdump.py", "--types", "GPS_RAW_INT,GPS_GLOBAL_ORIGIN",
                str(tlogs / "sitl-offboard.tlog"))
    gps = [line for line in out.splitlines() if "GPS_RAW_INT {" in line]
    assert len(gps) > 50, out[:2000]
    assert all("fix_type : 3" in line for line in gps)
    sats = [int(m) for m in re.findall(r"satellites_visible : (\d+)", out)]
    assert sats and min(sats) >= 6
    assert out.count("GPS_GLOBAL_ORIGIN {") == 1 and "latitude : 473977420" in out


def test_mavflightmodes_sees_hold_offboard_land(tlogs):
    out = _tool("mavflightmodes.py", str(tlogs / "sitl-offboard.tlog"))
    modes = re.findall(r"MAV\.flightmode=(\S+)", out)
    assert modes, out
    # pymavlink's names of PX4's nav states: AUTO.LOITER, OFFBOARD, AUTO.LAND
    assert [m for m in modes if m in ("LOITER", "OFFBOARD", "LAND")][:3] == ["LOITER", "OFFBOARD", "LAND"], out


def test_mavgpslock_finds_the_fix(tlogs):
    out = _tool("mavgpslock.py", str(tlogs / "sitl-offboard.tlog"))
    assert re.search(r"^Locked at .* after \d+ seconds", out, re.M), out
    assert "Total time locked:" in out and "Lost GPS lock" not in out, out
