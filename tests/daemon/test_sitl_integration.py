"""The daemon against plant-sitl over loopback UDP, in lockstep (the SITL advances one
position period per setpoint; when the stream stops it runs free at --speed 5): one full
`offboard demo` flight and each safety behaviour. Free ports, bounded in time."""

import argparse
import asyncio
import json
import math
import os
import signal
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from offboard.commands import demo
from offboard.commands.demo import Sitl
from offboard.commands.run import fly
from offboard.config import default_config_path, load_config
from offboard.daemon import ExitCode
from offboard.transport.endpoint import free_udp_ports
from offboard.transport.tlog import read_tlog

FLIGHT = default_config_path("flight.yaml")
SHORT = ["scenario.trajectory.name=hover", "daemon.track_vehicle_s=6", "daemon.takeoff_vehicle_s=3",
         "daemon.metrics_start_s=1", "sitl.arming_refused_after_boot_s=1.0"]


def ports4():
    return free_udp_ports(4)


def sitl_cmd(ports, log_dir, overrides, lockstep=True, speed=5.0):
    a, b, c, d = ports
    cmd = [sys.executable, "-m", "plant_sitl", "--config", str(FLIGHT)]
    for ov in overrides + [f"sitl.offboard_local_port={a}", f"sitl.offboard_remote_port={b}",
                           f"sitl.gcs_local_port={c}", f"sitl.gcs_remote_port={d}"]:
        cmd += ["--set", ov]
    cmd += (["--lockstep"] if lockstep else []) + ["--speed", str(speed), "--log-dir", str(log_dir)]
    return cmd


class Gcs:
    """A ground station on the SITL's GCS link (someone else than the daemon)."""

    def __init__(self, ports):
        self.dest = ("127.0.0.1", ports[2])
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", ports[3]))
        self.sock.settimeout(0.05)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = mavlink2.MAVLink(None)

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.sock.sendto(bytes(self.mav.command_long_encode(1, 1, cmd, 0, *p).pack(self.mav)), self.dest)
        self.mav.seq = (self.mav.seq + 1) % 256

    def wait_ack(self, cmd, timeout_s=5.0):
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    return m.result
        return None

    def close(self):
        self.sock.close()


def flight(tmp_path, overrides, on_phase=None, sitl_overrides=None, before=None, timeout_s=60.0,
           plots=False):
    """Fly the daemon against a fresh SITL; ``on_phase(phase, core, sitl, loop)`` is called at
    each phase change. Returns (core, metrics, sitl return code, sitl)."""
    ports = ports4()
    cfg = load_config(FLIGHT, overrides + [f"daemon.connect=udpin:127.0.0.1:{ports[1]}"])
    sitl = Sitl(sitl_cmd(ports, tmp_path, overrides + (sitl_overrides or [])), tmp_path / "sitl.log")
    state = {"ports": ports}

    def ready(_ep):
        sitl.start()
        if before is not None:
            before(sitl, state)

    def hook(now, level, text, core):
        if level == "phase" and on_phase is not None:
            on_phase(text, core, sitl, state)

    t0 = time.monotonic()
    try:
        core, m = fly(cfg, cfg.daemon.connect, tmp_path, plots=plots, quiet=True, ready=ready,
                      log_hook=hook)
    finally:
        if sitl.proc is not None and sitl.proc.poll() is None:
            try:
                os.kill(sitl.proc.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        rc = sitl.stop()
    assert time.monotonic() - t0 < timeout_s
    return core, m, rc, state


def tlog_messages(path, src_comp):
    rx = mavlink2.MAVLink(None)
    out = []
    for t_us, pkt in read_tlog(path):
        for msg in rx.parse_buffer(pkt) or []:
            if msg.get_srcComponent() == src_comp:
                out.append((t_us, msg))
    return out


def truth(tmp_path):
    with np.load(tmp_path / "truth.npz") as z:
        return {k: z[k] for k in z.files}


def when_tracked(core, vehicle_s, fn, poll_s=0.002):
    """Call ``fn`` once the daemon has tracked for ``vehicle_s`` of vehicle time (its samples'
    time_boot_ms), polled on its event loop: in lockstep a flight runs many times faster than
    real time on a fast host, so a wall-clock delay could land after the tracking phase."""
    loop = asyncio.get_running_loop()

    def check():
        t0, tb = core.track_t0_tb, core.last_pos_tb
        if t0 is not None and tb is not None and tb - t0 >= vehicle_s * 1000.0:
            fn()
        else:
            loop.call_later(poll_s, check)
    check()


def error_figure_info(run_dir):
    """Fig. 7's sources and x range, from the PNG's Description."""
    from PIL import Image
    with Image.open(run_dir / "fig7_tracking_error.png") as im:
        desc = im.info["Description"]
    series, t = desc.split("; t: ")
    lo, hi = t.rstrip(" s").split(" .. ")
    return series[len("series: "):].split("; "), float(lo), float(hi)


def assert_replays_as_recorded(run_dir, exit_code):
    """`offboard replay` of the flight just flown: every setpoint bit for bit, the same
    ending (exit code and reason) as recorded, exit 0."""
    from offboard import cli
    import contextlib
    import io
    rec = json.loads((run_dir / "metrics.json").read_text())["daemon"]
    assert rec["exit_code"] == exit_code, rec["reason"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["replay", str(run_dir / "flight.tlog"), "--json"])
    j = json.loads(buf.getvalue())
    assert (j["replayed_exit_code"], j["replayed_reason"]) == (rec["exit_code"], rec["reason"])
    assert j["bit_identical"] and j["only_recorded"] == j["only_replayed"] == 0, j
    assert rc == 0
    assert j["ending_matches"] and j["recorded_exit_code"] == exit_code
    # the text verdict says the same
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(["replay", str(run_dir / "flight.tlog")]) == 0
    assert f"replayed core: exit {exit_code} (" in buf.getvalue()
    assert "as recorded; bit-identical" in buf.getvalue()


# ------------------------------------------------------------------------------------------

def test_demo_full_flight_lands_disarms_and_tracks(tmp_path, capsys):
    args = argparse.Namespace(config=None, overrides=[], out=str(tmp_path), lockstep=False,
                              speed=None, trajectory=None, no_plots=False, quiet=True,
                              signing_key=None)
    t0 = time.monotonic()
    rc = demo.run(args)
    wall = time.monotonic() - t0
    out = capsys.readouterr().out
    assert rc == 0, out
    assert wall < 90.0
    for f in ("flight.tlog", "trace.csv", "metrics.json", "config.yaml", "fig4_position.png",
              "fig6_trajectory_3d.png", "fig7_tracking_error.png", "sitl-offboard.tlog", "sitl-gcs.tlog",
              "sitl_metrics.json", "truth.npz", "truth_metrics.json"):
        assert (tmp_path / f).is_file(), f
    m = json.loads((tmp_path / "metrics.json").read_text())
    # Fig. 7: ground truth beside telemetry, from take-off (5 s before the tracking start)
    # to the landing
    series, t_lo, t_hi = error_figure_info(tmp_path)
    assert series == ["telemetry", "ground truth"]
    assert t_lo == pytest.approx(-5.0, abs=0.011)
    assert t_hi > 20.0 + 1.0          # past the tracking (20 s) and the descent
    assert m["verdict"] == m["ground_truth"]["verdict"] == "ok"
    assert m["ground_truth"]["pos_rms_3d_m"] <= 0.005
    assert m["pos_rms_3d_m"] <= 0.005
    assert m["torque_tv_nm_s"] is None and "torque_tv_nm_s" in m["unavailable"]
    assert m["loop"]["tracking"]["setpoints"] >= 1900
    tr = truth(tmp_path)
    assert not tr["armed"][-1]
    # pymavlink's own reader takes the tlog
    from pymavlink import mavutil
    mlog = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
    n = 0
    while mlog.recv_match(type="SET_ATTITUDE_TARGET") is not None:
        n += 1
    assert n == m["daemon"]["setpoints_sent"]
    assert "pos_rms_3d_m (ground truth)" in out


def test_signal_during_tracking_lands_stops_streaming_exits_nonzero(tmp_path):
    def on_phase(phase, core, sitl, st):
        if phase == "track":
            when_tracked(core, 0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    # the SITL stays in lockstep (<= 200 ms wall per sample) for COM_OF_LOSS_T of sim time
    # after the last setpoint; a short one lets it run free at once when we stop streaming
    core, m, rc, _ = flight(tmp_path, SHORT, on_phase, sitl_overrides=["sitl.px4.COM_OF_LOSS_T=0.1"])
    assert core.exit_code == ExitCode.SIGNAL, core.reason
    assert "SIGINT" in core.reason and "landed and disarmed" in core.reason
    assert rc == 0
    msgs = tlog_messages(tmp_path / "flight.tlog", 191)
    t_land = next(t for t, msg in msgs if msg.get_type() == "COMMAND_LONG" and msg.command == 21)
    assert not [t for t, msg in msgs if msg.get_type() == "SET_ATTITUDE_TARGET" and t > t_land]
    tr = truth(tmp_path)
    assert not tr["armed"][-1] and tr["pos_ned_m"][-1][2] > -0.1       # on the ground
    assert_replays_as_recorded(tmp_path, ExitCode.SIGNAL)


def test_truth_metrics_after_sigint_use_the_tracking_window_and_say_cut_short(tmp_path):
    """SIGINT 1.5 s into tracking: the ground-truth metrics cover the same tracked samples as
    the telemetry metrics (not the failsafe landing against the reference that went on), and
    both say the flight was cut short."""
    from offboard.records import ground_truth_metrics_npz

    def on_phase(phase, core, sitl, st):
        if phase == "track":
            when_tracked(core, 1.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    core, m, rc, _ = flight(tmp_path, SHORT, on_phase, sitl_overrides=["sitl.px4.COM_OF_LOSS_T=0.1"],
                            plots=True)
    assert core.exit_code == ExitCode.SIGNAL, core.reason
    # offboard run's Fig. 7 (telemetry): from take-off (3 s before tracking) to the disarm
    # after the failsafe landing
    series, t_lo, t_hi = error_figure_info(tmp_path)
    assert series == ["telemetry"]
    assert t_lo == pytest.approx(-3.0, abs=0.011)
    assert t_hi == pytest.approx((core.last_pos_tb - core.track_t0_tb) / 1000.0, abs=1e-9)
    assert t_hi > 1.5 + 1.0
    g = ground_truth_metrics_npz(core, tmp_path / "truth.npz")
    assert g["diverged"] is False and g["pos_rms_3d_m"] < 0.01 and g["pos_max_3d_m"] < 0.02, g
    for mm in (m, g):
        w = mm["tracking_window"]
        assert mm["verdict"] == "cut_short" and w["cut_short"], mm
        assert 1.5 <= w["tracked_s"] < 2.5 and w["planned_s"] == 6.0
        assert "SIGINT" in w["ended_by"]
        assert mm["diverged"] is False
        assert mm["pos_rms_3d_m"] < 0.01 and mm["pos_max_3d_m"] < 0.02, mm
    assert g["tracking_window"] == m["tracking_window"]
    # the same samples: truth is published with every LOCAL_POSITION_NED the daemon steps on
    assert g["pos_rms_3d_m"] == pytest.approx(m["pos_rms_3d_m"], rel=0.05)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["verdict"] == "cut_short"


def test_heartbeat_loss_stops_streaming_and_exits_nonzero(tmp_path):
    def on_phase(phase, core, sitl, st):
        if phase == "track":
            def freeze():
                st["frozen_at"] = time.monotonic()
                os.kill(sitl.proc.pid, signal.SIGSTOP)
            when_tracked(core, 0.5, freeze)
    t0 = time.monotonic()
    core, m, rc, st = flight(tmp_path, SHORT, on_phase)
    assert core.exit_code == ExitCode.LINK_LOST, core.reason
    assert "heartbeat lost" in core.reason
    end = core.phase_times["done"]
    # fires 3 s after the next heartbeat was due (last + 1 s), with float rounding
    assert 4.0 - 1e-9 <= end - core.session.last_heartbeat_at < 4.5
    msgs = tlog_messages(tmp_path / "flight.tlog", 191)
    sps = [t for t, msg in msgs if msg.get_type() == "SET_ATTITUDE_TARGET"]
    # the tlog is wall microseconds; the core's time is (stamp - time_base_us) / 1e6, so the
    # loss was declared at this stamp: no setpoint after it, and none for the whole silence
    # before it either (the SITL was frozen, so nothing came in to answer)
    base_us = m["daemon"]["time_base_us"]
    loss_us = base_us + round(end * 1e6)
    assert sps and sps[0] < loss_us
    assert not [t for t in sps if t > loss_us], (loss_us, [t for t in sps if t > loss_us][:5])
    # the stream stopped with the telemetry (at the freeze, < 1 s after the last heartbeat),
    # not only when the loss was declared 4 s after it
    assert (loss_us - sps[-1]) / 1e6 >= 3.0 - 0.05, (sps[-1], loss_us)
    assert_replays_as_recorded(tmp_path, ExitCode.LINK_LOST)


def test_mode_taken_away_stops_commanding_and_reports(tmp_path):
    def on_phase(phase, core, sitl, st):
        if phase == "track":
            def take():
                g = Gcs(st["ports"])
                g.command(176, 1 | 128, 4, 3)          # an operator selects Hold
                st["gcs"] = g
            when_tracked(core, 0.5, take)
    core, m, rc, st = flight(tmp_path, SHORT, on_phase)
    st["gcs"].close()
    assert core.exit_code == ExitCode.MODE_TAKEN, core.reason
    assert "AUTO.LOITER" in core.reason and "stopped commanding" in core.reason
    msgs = tlog_messages(tmp_path / "flight.tlog", 191)
    cmds = [msg.command for t, msg in msgs if msg.get_type() == "COMMAND_LONG"]
    assert 21 not in cmds and cmds.count(176) == 1          # no fight: no landing, no re-request
    assert_replays_as_recorded(tmp_path, ExitCode.MODE_TAKEN)


def test_breach_fails_safe_lands_and_replays(tmp_path):
    # the hover point is 2 m above take-off: a 1.2 m ceiling is breached during the climb
    core, m, rc, _ = flight(tmp_path, SHORT + ["safety.max_altitude_m=1.2"],
                            sitl_overrides=["sitl.px4.COM_OF_LOSS_T=0.1"])
    assert core.exit_code == ExitCode.BREACH, core.reason
    assert "max_altitude_m" in core.reason and "landed and disarmed" in core.reason
    assert_replays_as_recorded(tmp_path, ExitCode.BREACH)
    assert m["verdict"] == "cut_short"


class DroppingProxy:
    """A UDP relay between the daemon and the SITL's offboard link that drops the daemon's
    SET_ATTITUDE_TARGET frames (a broken or filtered stream): the SITL never sees a signal."""

    def __init__(self, sitl_local, listen_port):
        import threading
        self.to_sitl = ("127.0.0.1", sitl_local)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", listen_port))      # where the SITL sends (its remote)
        self.sock.settimeout(0.05)
        self.daemon_addr = None
        self.dropped = 0
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while self.running:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            if addr == self.to_sitl:
                if self.daemon_addr is not None:
                    self.sock.sendto(data, self.daemon_addr)
            else:
                self.daemon_addr = addr
                if len(data) > 9 and data[0] == 0xFD and data[7] == 82 and data[8] == 0:
                    self.dropped += 1
                    continue
                self.sock.sendto(data, self.to_sitl)

    def close(self):
        self.running = False
        self.thread.join(2)
        self.sock.close()


def test_offboard_refused_reports_ack_and_statustext(tmp_path):
    # an operator armed the vehicle (in Hold) and the daemon's setpoints do not reach the
    # SITL: while armed, PX4 (and the SITL) refuse OFFBOARD without a signal
    ports = ports4()
    proxy = DroppingProxy(ports[0], ports[1])
    cfg = load_config(FLIGHT, SHORT + ["daemon.offboard_retry_s=0.2",
                                       f"daemon.connect=udpout:127.0.0.1:{ports[1]}"])
    # real time: the relay is a Python thread and must keep up with every datagram
    sitl = Sitl(sitl_cmd(ports, tmp_path, SHORT + ["sitl.px4.COM_DISARM_PRFLT=0"], speed=1.0),
                tmp_path / "sitl.log")

    def ready(_ep):
        sitl.start()
        g = Gcs(ports)
        try:
            for _ in range(20):         # refused for 1 s of sim time after boot
                g.command(400, 1)
                if g.wait_ack(400, 1.0) == 0:
                    break
                time.sleep(0.2)
            else:
                pytest.fail("could not arm the SITL from the GCS link")
        finally:
            g.close()
    try:
        core, m = fly(cfg, cfg.daemon.connect, tmp_path, plots=False, quiet=True, ready=ready)
    finally:
        rc = sitl.stop()
        proxy.close()
    assert core.exit_code == ExitCode.REFUSED, core.reason
    assert "OFFBOARD refused after 3 attempts" in core.reason
    assert "TEMPORARILY_REJECTED" in core.reason
    # the autopilot's STATUSTEXT (the SITL cuts it at 50 characters, without MAVLink 2 chunks)
    assert "Switching to Offboard is currently not available" in core.reason
    assert proxy.dropped > 50
    acks = [msg for t, msg in tlog_messages(tmp_path / "flight.tlog", 1)
            if msg.get_type() == "COMMAND_ACK" and msg.command == 176]
    results = [a.result for a in acks]
    assert results.count(1) == 3 and results.count(0) >= 3      # ACCEPTED, then the verdict
    cmds = [msg.command for t, msg in tlog_messages(tmp_path / "flight.tlog", 191)
            if msg.get_type() == "COMMAND_LONG"]
    assert 400 not in cmds


def test_signed_link_flies_with_a_sitl_that_requires_signing(tmp_path):
    key = tmp_path / "key.txt"
    key.write_text("correct horse battery staple\n")
    ports = ports4()
    ov = SHORT + ["daemon.track_vehicle_s=2"]
    cfg = load_config(FLIGHT, ov + [f"daemon.connect=udpin:127.0.0.1:{ports[1]}"])
    sitl = Sitl(sitl_cmd(ports, tmp_path, ov) + ["--signing-key", str(key), "--require-signing"],
                tmp_path / "sitl.log")
    try:
        core, m = fly(cfg, cfg.daemon.connect, tmp_path, plots=False, quiet=True,
                      signing_key_file=str(key), ready=lambda ep: sitl.start())
    finally:
        rc = sitl.stop()
    assert core.exit_code == ExitCode.OK, core.reason
    link = m["daemon"]["link"]
    assert link["frames_ok"] > 500 and link["bad_signature"] == 0
    # every frame the daemon sent is signed (MAVLink 2 incompat flag 0x01)
    pkts = [p for _, p in read_tlog(tmp_path / "flight.tlog") if p[0] == 0xFD and p[6] == 191]
    assert pkts and all(p[2] & 0x01 for p in pkts)
