"""Issue 14, item 2: the SITL's estimator model reports what a genuine PX4 SIH's EKF2 reports,
band by band.

tests/data/px4_sih_estimator_bands.json holds the RMS per frequency band of LOCAL_POSITION_NED
minus SIH's truth in the genuine identification flight (scripts/px4_estimator_fit.py
--bands-json; tests/data/SOURCES.md). The SITL's model with configs/px4-sih.yaml's
``sitl.noise`` (plant_sitl/noise.py's GaussMarkov drifts plus white noise at the 100 Hz
LOCAL_POSITION_NED rate), over a long simulated record, must give each band from 0.1 to 10 Hz
within a factor 1.67 of PX4's (the loop acts there; below 0.1 Hz one 2-minute recording holds a
few cycles only). The model fitted to the time-domain figures alone failed this: white noise
twice PX4's at 5-10 Hz and a vertical drift 1.6 to 10 times too rough from 0.5 Hz up.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from offboard.config import default_config_path, load_config
from plant_sitl.noise import GaussMarkov

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "scripts"))
from px4_estimator_fit import band_rms  # noqa: E402

BANDS = json.loads((REPO / "tests" / "data" / "px4_sih_estimator_bands.json").read_text())
RATE_HZ, RECORD_S = 100.0, 1200.0
FACTOR = 1.67


def _sitl_bands(noise, kind: str):
    """Band RMS of the SITL's reported error per axis (N, E, D) over RECORD_S: the drift
    (position: pos_drift_*; velocity: its own vel_drift_*) plus the white noise."""
    if kind == "position":
        gm = GaussMarkov(noise.pos_drift_std_m, noise.pos_drift_tau_s, 1.0 / RATE_HZ, 11,
                         noise.pos_drift_smooth_s)
        white = noise.pos_std_m
    else:
        gm = GaussMarkov(noise.vel_drift_std_m_s, noise.vel_drift_tau_s, 1.0 / RATE_HZ, 11)
        white = noise.vel_std_m_s
    n = int(RECORD_S * RATE_HZ)
    t = np.arange(n) / RATE_HZ
    x = np.array([gm.at(k) for k in range(n)])
    rng = np.random.default_rng(5)
    x = x + rng.normal(0.0, 1.0, x.shape) * np.asarray(white)
    return [band_rms(t, x[:, k]) for k in range(3)]


@pytest.fixture(scope="module")
def noise():
    return load_config(default_config_path("px4-sih.yaml")).sitl.noise


@pytest.mark.parametrize("kind,unit", [("position", "m"), ("velocity", "m_s")])
def test_the_estimator_models_error_spectrum_is_px4s(noise, kind, unit):
    sitl = _sitl_bands(noise, kind)
    lo = BANDS["bands_hz"][:-1]
    use = [i for i, f in enumerate(lo) if f >= 0.1]
    for axis, model in (("h", np.sqrt((sitl[0] ** 2 + sitl[1] ** 2) / 2.0)), ("d", sitl[2])):
        px4 = np.asarray(BANDS[f"{kind}_{axis}_{unit}"])
        ratio = model[use] / px4[use]
        assert np.all(ratio <= FACTOR) and np.all(ratio >= 1.0 / FACTOR), (kind, axis, ratio.round(2))


def test_the_time_domain_fit_alone_is_not_px4s(noise):
    """The test above can fail: the earlier sitl.noise (every part above 0.5 Hz taken as white
    noise, D's drift fitted to its 0.5 s roughness) misses PX4's spectrum."""
    old = noise.__class__(**{**noise.__dict__, "pos_std_m": (0.010, 0.010, 0.008),
                             "pos_drift_tau_s": (3.85, 3.85, 6.15),
                             "pos_drift_smooth_s": (1.0, 1.0, 0.05)})
    sitl = _sitl_bands(old, "position")
    px4 = np.asarray(BANDS["position_d_m"])
    assert sitl[2][-1] / px4[-1] > 5.0          # 5-10 Hz, D
