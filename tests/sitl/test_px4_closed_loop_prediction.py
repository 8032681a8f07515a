"""The closed loop (issue 14, item 3): the SITL with configs/px4-sih.yaml (PX4's inner loop,
SIH's vehicle) flying each recorded genuine-PX4 flight's config and arguments predicts that
flight's position RMS within +-30 % and its limit-cycle frequency (the peak of the horizontal
position-error spectrum above 0.5 Hz, per axis) within +-20 %. The recorded figures:
tests/data/px4_sih_daemon_flights.json. The daemon and the SITL fly in one process, in
simulation time (tests/inprocess_flight.py)."""

import json

import numpy as np
import pytest
import yaml

from offboard.benchmarks.px4_fit import spectrum_peak
from offboard.config import config_from_dict, default_config_path
from offboard.records import TRACK_CODE, col, telemetry_metrics, trace_array
from tests.conftest import REPO
from tests.inprocess_flight import InProcessFlight

RECORDED = json.loads((REPO / "tests" / "data" / "px4_sih_daemon_flights.json").read_text())
# the daemon's sections of the config those flights flew (the daemon of 22d38da)
RECORDED_DAEMON = yaml.safe_load((REPO / "tests" / "data" / "px4_sih_daemon_config_22d38da.yaml").read_text())


def recorded_config(sets):
    """configs/px4-sih.yaml's SITL sections (PX4's inner loop, SIH's vehicle) with the
    recorded flights' daemon sections: the daemon's later features off by their absence."""
    raw = yaml.safe_load(default_config_path("px4-sih.yaml").read_text())
    raw.update(RECORDED_DAEMON)
    return config_from_dict(raw, sets)


def test_the_recorded_daemon_config_has_the_new_features_off():
    cfg = recorded_config([])
    d, pc = cfg.daemon, cfg.position_controller
    assert (d.inner_loop_delay_s, d.predictor_bias_rad_s, d.attitude_filter_hz) == (0.0, 0.0, 0.0)
    assert pc.feedforward is False and pc.c1 == (5.0,) * 3 and pc.thrust_max_n == 12.0
    assert cfg.attitude_controller.law == "px4"
# the gentle-gain helix is lag-dominated (no limit cycle); its error on PX4 (0.253 m, north
# 0.22 m, up 0.08 m) is larger than the SITL predicts (0.16 m in this in-process flight, 0.18 m
# over UDP): not predicted within 30 % until the SITL models PX4's estimator (LOCAL_POSITION_NED
# against SIH's truth: drift, corrections in jumps), which it does not yet
NOT_YET = {"daemon_helix_soft": "estimator lag and noise not modelled in the SITL yet"}
FOLDERS = [pytest.param(k, marks=pytest.mark.xfail(reason=NOT_YET[k], strict=True))
           if k in NOT_YET else k for k in RECORDED if not k.startswith("_")]


@pytest.mark.parametrize("folder", FOLDERS)
def test_the_sitl_predicts_the_genuine_px4_flight(folder):
    rec = RECORDED[folder]
    # GIVEN the recorded flight's daemon (px4-sih.yaml of that day) and arguments, flown on
    # the SITL's PX4 inner loop
    cfg = recorded_config(rec["sets"])
    fl = InProcessFlight(cfg)
    assert fl.run(max_sim_s=90.0) == 0
    tr = trace_array(fl.core)
    m = telemetry_metrics(fl.core, tr)
    # THEN the position RMS is within 30 % of the genuine PX4's
    assert abs(m["pos_rms_3d_m"] / rec["pos_rms_3d_m"] - 1.0) <= 0.30, (m["pos_rms_3d_m"], rec)
    # AND the error spectrum's peak above 0.5 Hz within 20 %, east and north
    trk = tr[col(tr, "phase") == TRACK_CODE]
    t = (col(trk, "time_boot_ms") - fl.core.track_t0_tb) / 1000.0
    w = (t >= cfg.daemon.metrics_start_s) & (t < cfg.daemon.track_vehicle_s)
    for k, ax in enumerate("en"):
        e = col(trk, f"pos_{ax}_m")[w] - col(trk, f"ref_{ax}_m")[w]
        f, _ = spectrum_peak(t[w], e)
        assert abs(f / rec["peak_hz"][k] - 1.0) <= 0.20, (ax, f, rec["peak_hz"][k])
