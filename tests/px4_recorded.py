"""The recorded genuine-PX4 SIH daemon flights (tests/data/px4_sih_daemon_flights.json) and
how the SITL re-flies one of them in one process: configs/px4-sih.yaml's SITL sections (PX4's
inner loop, SIH's vehicle, EKF2's telemetry errors) with the daemon sections those flights
flew (the daemon of 22d38da, tests/data/px4_sih_daemon_config_22d38da.yaml: the daemon's
later features off by their absence). Used by tests/sitl/test_px4_closed_loop_prediction.py
and scripts/px4_closed_loop_prediction.py."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from offboard.benchmarks.px4_fit import spectrum_peak
from offboard.config import config_from_dict, default_config_path
from offboard.records import TRACK_CODE, col, telemetry_metrics, trace_array
from tests.inprocess_flight import InProcessFlight

DATA = Path(__file__).resolve().parent / "data"
RECORDED = json.loads((DATA / "px4_sih_daemon_flights.json").read_text())
FOLDERS = [k for k in RECORDED if not k.startswith("_")]
RECORDED_DAEMON = yaml.safe_load((DATA / "px4_sih_daemon_config_22d38da.yaml").read_text())


def recorded_config(sets):
    raw = yaml.safe_load(default_config_path("px4-sih.yaml").read_text())
    raw.update(RECORDED_DAEMON)
    return config_from_dict(raw, sets)


def fly_recorded(sets):
    """(exit code, telemetry metrics over the tracking window, [(peak Hz above 0.5 Hz, share
    of the power above 0.5 Hz) east, north]) of one in-process flight; metrics None unless
    the flight exited 0."""
    cfg = recorded_config(sets)
    fl = InProcessFlight(cfg)
    rc = fl.run(max_sim_s=90.0)
    if rc != 0:
        return rc, None, None
    tr = trace_array(fl.core)
    m = telemetry_metrics(fl.core, tr)
    trk = tr[col(tr, "phase") == TRACK_CODE]
    t = (col(trk, "time_boot_ms") - fl.core.track_t0_tb) / 1000.0
    w = (t >= cfg.daemon.metrics_start_s) & (t < cfg.daemon.track_vehicle_s)
    spec = [spectrum_peak(t[w], col(trk, f"pos_{a}_m")[w] - col(trk, f"ref_{a}_m")[w]) for a in "en"]
    return rc, m, spec
