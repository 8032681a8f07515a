"""What a run directory and the summary tell a user, on flights against the fake PX4 (sans-I/O,
simulation time): the tracking verdict and its bound, the loop rate in vehicle time beside
the speed-up over real time, and the console log (clocks named, repeats collapsed)."""

import io
import json

import pytest

from offboard.commands.run import print_summary
from offboard.config import ConfigError, load_config
from offboard.console import HEADER, LogPrinter
from offboard.daemon import DaemonCore, ExitCode
from offboard.daemon_io import LoopStats
from offboard.records import TrackingWindow, tracking_verdict, write_run_dir

from .fake_px4 import FakePx4, run

SHORT = ["daemon.track_vehicle_s=4", "daemon.takeoff_vehicle_s=3", "daemon.metrics_start_s=1"]


def fly(extra=(), log=None, **run_kw):
    cfg = load_config(None, SHORT + list(extra))
    core = DaemonCore(cfg, log=log)
    run(core, FakePx4(arm_refused_s=0.0), max_s=60, **run_kw)
    return core


def summary(m, out):
    buf = io.StringIO()
    print_summary(m, out, file=buf)
    return buf.getvalue()


def test_tracking_bound_key_default_and_bounds():
    assert load_config(None).daemon.tracking_bound_m == 0.10
    assert load_config(None, ["daemon.tracking_bound_m=0.5"]).daemon.tracking_bound_m == 0.5
    with pytest.raises(ConfigError, match=r"daemon\.tracking_bound_m: must be > 0\.0 m \(got 0\.0\)"):
        load_config(None, ["daemon.tracking_bound_m=0.0"])
    with pytest.raises(ConfigError, match=r"daemon\.tracking_bound_m: must be <= 100\.0 m"):
        load_config(None, ["daemon.tracking_bound_m=1000"])


def test_verdict_rule_order():
    full = TrackingWindow(0, 4000, 4.0, True, "the trajectory's end")
    cut = TrackingWindow(0, 1500, 4.0, False, "exit 7: SIGINT")
    assert tracking_verdict({"pos_rms_3d_m": 0.01, "diverged": False}, full, 0.1) == "ok"
    assert tracking_verdict({"pos_rms_3d_m": 0.1, "diverged": False}, full, 0.1) == "ok"
    assert tracking_verdict({"pos_rms_3d_m": 0.2, "diverged": False}, full, 0.1) == "missed_bound"
    assert tracking_verdict({"pos_rms_3d_m": None, "diverged": False}, full, 0.1) == "missed_bound"
    assert tracking_verdict({"pos_rms_3d_m": 0.01, "diverged": False}, cut, 0.1) == "cut_short"
    assert tracking_verdict({"pos_rms_3d_m": 0.2, "diverged": False}, cut, 0.1) == "cut_short"
    assert tracking_verdict({"pos_rms_3d_m": 20.0, "diverged": True}, cut, 0.1) == "diverged"
    assert tracking_verdict({"pos_rms_3d_m": 20.0, "diverged": True}, full, 0.1) == "diverged"


def test_flight_that_missed_its_bound_exits_0_and_says_so(tmp_path):
    # the fake's perfect attitude loop tracks to about a millimetre: a 10 um bound is missed
    core = fly(["daemon.tracking_bound_m=0.00001"])
    assert core.exit_code == ExitCode.OK, core.reason         # the exit code stays about safety
    m = write_run_dir(tmp_path, core, LoopStats(), plots=False)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["verdict"] == m["verdict"] == "missed_bound"
    assert saved["tracking_bound_m"] == 1e-5
    assert saved["tracking_window"]["cut_short"] is False
    assert saved["pos_rms_3d_m"] > 1e-5
    text = summary(m, tmp_path)
    assert "0 (landed and disarmed)" in text
    assert (f"missed_bound: pos_rms_3d_m {m['pos_rms_3d_m']:.4g} m > daemon.tracking_bound_m "
            f"1e-05 m") in text
    # the same flight with the default bound is ok
    core = fly()
    m = write_run_dir(tmp_path / "ok", core, LoopStats(), plots=False)
    assert m["verdict"] == "ok" and m["pos_rms_3d_m"] < 0.10
    assert "ok (pos_rms_3d_m" in summary(m, tmp_path / "ok")


def test_summary_loop_rate_in_vehicle_time_and_speed_up(tmp_path):
    # the daemon's clock advances 1 ms per 10 ms position period: 10 times real time
    core = fly(wall_per_step=0.001)
    assert core.exit_code == ExitCode.OK, core.reason
    m = write_run_dir(tmp_path, core, LoopStats(), plots=False)
    lp = m["loop"]["tracking"]
    assert lp["rate_vehicle_hz"] == pytest.approx(100.0, rel=1e-9)
    assert lp["speedup_over_real_time"] == pytest.approx(10.0, rel=1e-9)
    text = summary(m, tmp_path)
    assert "loop rate (tracking, vehicle time)  100 Hz" in text
    assert "speed-up over real time             10x" in text


def test_console_names_its_clocks_and_collapses_repeats():
    buf = io.StringIO()
    p = LogPrinter(file=buf)
    held = {}
    core = DaemonCore(load_config(None, SHORT),
                      log=lambda now, level, text: p(now, level, text, held["core"].last_pos_tb))
    held["core"] = core
    run(core, FakePx4(arm_refused_s=0.0), max_s=60)
    p.flush()
    lines = buf.getvalue().splitlines()
    assert lines[0] == HEADER and "wall" in HEADER and "vehicle" in HEADER
    n = sum(1 for _, _, text in core.log if text == "SET_MESSAGE_INTERVAL: ACCEPTED")
    assert n >= 10                  # one per stream asked for or switched off
    acks = [ln for ln in lines if "SET_MESSAGE_INTERVAL: ACCEPTED" in ln]
    assert len(acks) == 1 and acks[0].endswith(f"SET_MESSAGE_INTERVAL: ACCEPTED (x{n}, last at "
                                               f"{acks[0].split('last at ')[1]}"), acks
    # every other line is printed once, in order
    runs = []
    for _, level, text in core.log:
        if not runs or runs[-1] != (level, text):
            runs.append((level, text))
    assert len(lines) - 1 == len(runs)
    assert [ln[24:].split(" (x")[0].split(None, 1) for ln in lines[1:]] == \
        [[lv, tx] for lv, tx in runs]


def test_console_stamps_wall_and_vehicle_time():
    buf = io.StringIO()
    p = LogPrinter(file=buf)
    p(10.0, "phase", "wait_heartbeat", None)
    p(10.5, "phase", "track", 41530)
    p(10.5, "ack", "X", 41530)
    p(10.6, "ack", "X", 41540)
    p.flush()
    lines = buf.getvalue().splitlines()
    assert lines[1] == "[   0.000 |          -] phase      wait_heartbeat"
    assert lines[2] == "[   0.500 |     41.530] phase      track"
    assert lines[3] == "[   0.500 |     41.530] ack        X (x2, last at 0.600 s wall)"
