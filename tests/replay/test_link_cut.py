"""The link cut during tracking (``offboard demo --proxy cut_at=S``, real time, loopback UDP):
the SITL fails safe between COM_OF_LOSS_T and COM_OF_LOSS_T + 0.6 s of simulation time after
the last setpoint it received and returns; the daemon reports the loss within 3 s; and up to
the cut no record is missing from either tlog."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.logtools import Record, frame_header, inspect_tlog, scan_tlog
from pymavlink.dialects.v20 import common as mavlink2

REPO = Path(__file__).resolve().parents[2]
DAEMON = (1, 191)
VEHICLE = (1, 1)


def frames(path: Path) -> list[Record]:
    return [r for r in scan_tlog(path.read_bytes()) if isinstance(r, Record)]


def src(rs, ids):
    return [r for r in rs if frame_header(r.packet)[:2] == ids]


def is_subsequence(short, long) -> bool:
    it = iter(long)
    return all(any(a == b for b in it) for a in short)


@pytest.fixture(scope="module")
def cut_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("cut") / "run"
    cmd = [sys.executable, "-m", "offboard.cli", "demo", "--out", str(run), "--no-plots",
           "--proxy", "cut_at=8,seed=1",
           "--set", "daemon.prime_vehicle_s=0.5", "--set", "daemon.takeoff_vehicle_s=1.5",
           "--set", "daemon.metrics_start_s=0.5", "--set", "daemon.track_vehicle_s=12",
           "--set", "sitl.arming_refused_after_boot_s=0.5",
           "--set", "scenario.trajectory.name=hover",
           "--set", "scenario.trajectory.hover.position_m=[0,0,1]"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    return run, r


def test_daemon_reports_the_loss_within_3_s(cut_run):
    run, r = cut_run
    m = json.loads((run / "metrics.json").read_text())["daemon"]
    assert r.returncode != 0 and m["exit_code"] != 0              # a lost link is not a success
    phases = m["phases"]
    t0 = m["time_base_us"]
    last_rx = (src(frames(run / "flight.tlog"), VEHICLE)[-1].t_us - t0) / 1e6
    assert phases["track"] < last_rx < phases["track"] + 12.0     # the cut came while tracking
    t_report = phases.get("failsafe", phases["done"])
    assert 0.0 < t_report - last_rx <= 3.0
    assert "no fresh position sample" in r.stdout or "heartbeat lost" in r.stdout


def test_sitl_fails_safe_after_com_of_loss_t_and_returns(cut_run):
    run, _ = cut_run
    sm = json.loads((run / "sitl_metrics.json").read_text())
    cfg_loss_t = 1.0                                              # COM_OF_LOSS_T of the config
    mav = mavlink2.MAVLink(None)
    sps = [mav.decode(bytearray(r.packet)) for r in src(frames(run / "sitl-offboard.tlog"), DAEMON)
           if frame_header(r.packet)[2] == mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET]
    # a setpoint carries the time_boot_ms of the sample it answers: the SITL received the last
    # one at most a few ms of simulation time later
    last_sp_s = sps[-1].time_boot_ms / 1000.0
    failsafe = [t for t, text in sm["events"] if text.startswith("Failsafe")]
    assert len(failsafe) == 1 and sm["autopilot"]["failsafes"] == 1
    assert cfg_loss_t <= failsafe[0] - last_sp_s <= cfg_loss_t + 0.6
    s = inspect_tlog(run / "sitl-offboard.tlog")
    modes = [e["mode"] for e in s["timeline"] if e["kind"] == "mode"]
    assert modes[-1] in ("AUTO.RTL", "AUTO.LAND") and "OFFBOARD" in modes


def test_no_record_missing_from_either_tlog_up_to_the_cut(cut_run):
    run, _ = cut_run
    d, s = frames(run / "flight.tlog"), frames(run / "sitl-offboard.tlog")
    # daemon -> SITL: what the SITL received is exactly what the daemon sent, up to the cut
    d_out = [r.packet for r in src(d, DAEMON)]
    s_in = [r.packet for r in src(s, DAEMON)]
    assert len(s_in) > 300 and s_in == d_out[:len(s_in)]
    assert len(d_out) - len(s_in) <= 20                           # only what was sent after the cut
    # SITL -> daemon: the daemon's records have no sequence gap and are, in order, frames the
    # SITL recorded sending
    d_in = [r.packet for r in src(d, VEHICLE)]
    seqs = [p[4] for p in d_in]
    assert len(d_in) > 500
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))
    assert is_subsequence(d_in, [r.packet for r in src(s, VEHICLE)])
    # and each side's tlog holds every frame its codec counted as sent / accepted
    dm = json.loads((run / "metrics.json").read_text())["daemon"]["link"]
    # (CURRENT_MODE, 436, which PX4 sends too, is not in pymavlink's common dialect: the
    # daemon's codec counts it as an unknown id, not as accepted)
    assert dm["frames_ok"] + dm["unknown_id"] == len(d_in) and dm["unknown_id"] >= 1
    sm = json.loads((run / "sitl_metrics.json").read_text())["links"]["offboard"]
    assert sm["frames_ok"] == len(s_in)
