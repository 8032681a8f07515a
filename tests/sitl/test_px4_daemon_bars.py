"""Issue 14, item 4: the daemon with configs/px4-sih.yaml flies the SITL's PX4 inner loop well.

The daemon's sans-I/O core and the SITL's sans-I/O server in one process, in simulation time
(tests/inprocess_flight.py), so each flight takes seconds of CPU on a loaded machine. The bars
(issue 14's acceptance), on the telemetry the daemon saw over the tracking phase (2-20 s):
helix position RMS <= 0.05 m, attitude against the attitude target RMS <= 0.05 rad per axis,
tilt <= 0.3 rad while tracking, under 20 % of the horizontal position error's power above
0.5 Hz (no limit cycle; the helix is at 0.08 Hz), landed and disarmed (exit 0); the
figure-eight <= 0.10 m without a limit cycle; and the same config, unchanged, <= 0.10 m on the
helix when the SITL's vehicle is 0.8 x or 1.25 x as heavy, or has twice the drag.

The config as committed flies the SITL's EKF2 telemetry model (sitl.noise): the telemetry's
white noise is itself much of the measured error above 0.5 Hz, so the limit-cycle figure is
taken on the SITL's ground truth against the same reference.
"""

import numpy as np
import pytest

from offboard.benchmarks.px4_fit import spectrum_peak
from offboard.config import default_config_path, load_config
from offboard.records import TRACK_CODE, col, telemetry_metrics, trace_array
from tests.inprocess_flight import InProcessFlight

def fly(*sets):
    cfg = load_config(default_config_path("px4-sih.yaml"), list(sets))
    assert cfg.attitude_controller.law == "px4"        # the SITL flies PX4's inner loop
    fl = InProcessFlight(cfg)
    rc = fl.run(max_sim_s=90.0)
    tr = trace_array(fl.core)
    return rc, fl, tr, telemetry_metrics(fl.core, tr)


def hf_fractions(fl, tr, truth=False):
    """The fraction of the east / north position error's power above 0.5 Hz over the
    metrics window, on the telemetry (or the SITL's ground truth) against the reference."""
    core, d = fl.core, fl.cfg.daemon
    trk = tr[col(tr, "phase") == TRACK_CODE]
    t = (col(trk, "time_boot_ms") - core.track_t0_tb) / 1000.0
    w = (t >= d.metrics_start_s) & (t < d.track_vehicle_s)
    ref = col(trk, "ref_e_m", "ref_n_m")[w]
    if truth:
        a = fl.srv.truth.arrays()
        tt = (np.asarray(a["time_boot_ms"], float) - core.track_t0_tb) / 1000.0
        pos_ned = np.asarray(a["pos_ned_m"], float)
        pos = np.stack([np.interp(t[w], tt, pos_ned[:, 1]), np.interp(t[w], tt, pos_ned[:, 0])], 1)
    else:
        pos = col(trk, "pos_e_m", "pos_n_m")[w]
    return [spectrum_peak(t[w], pos[:, k] - ref[:, k])[1] for k in range(2)]


def assert_bars(rc, fl, tr, m, pos_max_m, att=True, truth=False):
    assert rc == 0 and fl.core.reason == "landed and disarmed", fl.core.reason
    assert m["pos_rms_3d_m"] <= pos_max_m, m["pos_rms_xyz_m"]
    if att:
        assert max(m["att_rms_rad"]) <= 0.05, m["att_rms_rad"]
        assert m["tilt_max_rad"] <= 0.3, m["tilt_max_rad"]
    hf = hf_fractions(fl, tr, truth)
    assert max(hf) < 0.20, hf


# The config as committed flies the SITL's EKF2 model (sitl.noise: a drifting reported position
# whose reported velocity disagrees with its derivative, fitted to a genuine PX4 SIH's spectrum).
# With the position observer, the drift filter (daemon.estimator_model) and the surface, network
# and filter as searched on 2026-12-25 over MAVLink (`offboard demo`, noise seeds 1-24, checked
# on seeds 25-48): in process the helix is 0.036-0.053 m over seeds 1-24 (mean 0.045; 20 of 24
# within 0.05 m; seeds 1 / 2 / 3 0.048 / 0.043 / 0.046 m), attitude target <= 0.050 rad; over
# MAVLink (tests/sitl/test_px4_demo_bars.py) 43 of 48 seeds within 0.05 m
# (docs/px4-sih-model.md). So issue 14's 0.05 m holds on most realizations, not on all.


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_issue_14s_helix_bar_on_three_seeds(seed):
    """Issue 14's bars on the helix, on three noise seeds: <= 0.05 m on telemetry, attitude
    against its target <= 0.05 rad per axis, tilt <= 0.3 rad, no limit cycle (truth), landed
    and disarmed."""
    rc, fl, tr, m = fly(f"sitl.noise.seed={seed}")
    assert_bars(rc, fl, tr, m, 0.05, truth=True)


def test_the_figure_eight_meets_its_bar():
    rc, fl, tr, m = fly("scenario.trajectory.name=figure8")
    assert_bars(rc, fl, tr, m, 0.10, att=False, truth=True)


def test_the_daemon_tracks_without_the_estimator_model():
    """The SITL without telemetry noise (the model the daemon was first fitted on)."""
    rc, fl, tr, m = fly("sitl.noise.enabled=false")
    assert_bars(rc, fl, tr, m, 0.05)


@pytest.mark.parametrize("plant", ["plant.mass_scale=0.8", "plant.mass_scale=1.25"])
def test_the_same_config_is_robust_to_the_mass(plant):
    rc, fl, tr, m = fly(plant)
    assert_bars(rc, fl, tr, m, 0.10, att=False, truth=True)


def test_the_same_config_is_robust_to_twice_the_drag():
    """With the drift filter's unmodelled acceleration (daemon.estimator_model) 0.071 m; the
    position observer alone took the drag error for a constant: 0.30 m."""
    rc, fl, tr, m = fly("plant.drag_scale=2.0")
    assert_bars(rc, fl, tr, m, 0.10, att=False, truth=True)


def test_the_reported_velocity_holds_the_estimators_offset():
    """The test can fail: without the position observer the law regulates the reported
    position with EKF2's inconsistent reported velocity and misses by far (0.28 m, seed 1)."""
    rc, fl, tr, m = fly("daemon.position_observer_rad_s=0", "daemon.estimator_model.enabled=false")
    assert rc == 0
    assert m["pos_rms_3d_m"] > 0.2, m["pos_rms_xyz_m"]


def test_the_old_daemon_limit_cycles_on_px4s_inner_loop():
    """The test can fail: the daemon's sections of the genuine flights' day (every new
    feature off) on the same SITL reproduce PX4's 0.67 Hz limit cycle."""
    rc, fl, tr, m = fly("daemon.inner_loop_delay_s=0", "daemon.predictor_bias_rad_s=0",
                        "daemon.position_observer_rad_s=0", "daemon.estimator_model.enabled=false",
                        "daemon.attitude_filter_hz=0", "position_controller.feedforward=false",
                        "position_controller.c1=5.0", "position_controller.alpha=2.5",
                        "position_controller.eps=0.05", "position_controller.beta=0.75",
                        "position_controller.rbf.gamma=50.0",
                        "position_controller.thrust_max_n=12.0")
    assert rc == 0
    assert m["pos_rms_3d_m"] > 0.2
    assert min(hf_fractions(fl, tr)) > 0.5
