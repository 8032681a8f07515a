"""The closed loop (issue 14, item 3): the SITL with configs/px4-sih.yaml (PX4's inner loop,
SIH's vehicle, EKF2's telemetry errors) flying each recorded genuine-PX4 flight's config and
arguments predicts that flight's position RMS within +-30 % and its limit-cycle frequency (the
peak of the horizontal position-error spectrum above 0.5 Hz, per axis) within +-20 %. The
recorded figures: tests/data/px4_sih_daemon_flights.json. The daemon and the SITL fly in one
process, in simulation time (tests/inprocess_flight.py).

The telemetry model's estimator drift is random (sitl.noise, seeded): one seed is one
realisation, as one recorded flight is one of PX4's, and single seeds spread by about +-30 %
on the gentle-gain helix. The prediction is the median over three seeds. A recorded flight
without a limit cycle (under 50 % of the error power above 0.5 Hz on both axes: the gentle
helix) has no limit-cycle frequency to predict; there the SITL must not limit-cycle either."""

import numpy as np
import pytest

from tests.px4_recorded import FOLDERS, RECORDED, fly_recorded, recorded_config

SEEDS = (1, 2, 3)
LIMIT_CYCLE_FRAC = 0.5


def fly(sets):
    """(position RMS 3-D, [east, north] peak above 0.5 Hz, [east, north] share of the power
    above 0.5 Hz) of one in-process flight over the tracking window."""
    rc, m, spec = fly_recorded(sets)
    assert rc == 0
    return m["pos_rms_3d_m"], [f for f, _ in spec], [fr for _, fr in spec]


def test_the_recorded_daemon_config_has_the_new_features_off():
    cfg = recorded_config([])
    d, pc = cfg.daemon, cfg.position_controller
    assert (d.inner_loop_delay_s, d.predictor_bias_rad_s, d.attitude_filter_hz) == (0.0, 0.0, 0.0)
    assert pc.feedforward is False and pc.c1 == (5.0,) * 3 and pc.thrust_max_n == 12.0
    assert cfg.attitude_controller.law == "px4"


@pytest.mark.parametrize("folder", FOLDERS)
def test_the_sitl_predicts_the_genuine_px4_flight(folder):
    rec = RECORDED[folder]
    # GIVEN the recorded flight's config (the daemon sections of px4-sih.yaml of that day) and arguments, flown on the SITL's PX4 inner loop and estimator
    # model with three noise seeds
    runs = [fly(list(rec["sets"]) + [f"sitl.noise.seed={s}"]) for s in SEEDS]
    rms = float(np.median([r[0] for r in runs]))
    # THEN the median position RMS is within 30 % of the genuine PX4's
    assert abs(rms / rec["pos_rms_3d_m"] - 1.0) <= 0.30, (rms, [r[0] for r in runs], rec)
    limit_cycle = max(rec["frac_above_0p5hz"]) >= LIMIT_CYCLE_FRAC
    for k, ax in enumerate("en"):
        if limit_cycle:
            # AND, where PX4 limit-cycled, the error spectrum's peak above 0.5 Hz (median
            # over the seeds) within 20 %, east and north
            f = float(np.median([r[1][k] for r in runs]))
            assert abs(f / rec["peak_hz"][k] - 1.0) <= 0.20, (ax, f, rec["peak_hz"][k])
        else:
            # AND, where it did not, no seed limit-cycles either
            fr = [r[2][k] for r in runs]
            assert max(fr) < LIMIT_CYCLE_FRAC, (ax, fr)


def test_without_the_estimator_model_the_gentle_helix_is_not_predicted():
    """The reason for the model, kept measurable: with sitl.noise off (truth reported) the
    gentle-gain helix's error is lag only, 0.16 m against PX4's 0.253 m (-37 %)."""
    rec = RECORDED["daemon_helix_soft"]
    rms, _, _ = fly(list(rec["sets"]) + ["sitl.noise.enabled=false"])
    assert rms / rec["pos_rms_3d_m"] - 1.0 < -0.30, rms
