#!/usr/bin/env python3
"""Does the drift Kalman filter (offboard/control/drift_kf.py) see a genuine PX4's EKF2 drift?

Offline, over the genuine daemon flights (``../shared/data/px4-sih/daemon_*``): the filter is
run on the LOCAL_POSITION_NED the daemon received (position and velocity) and the commands it
sent (its trace: roll, pitch, yaw, thrust; their model acceleration acting ``--horizon-s``
later, PX4's attitude lag plus the loop delay), with the estimator model of a config's
``daemon.estimator_model``. Its drift estimate d_hat is compared with what the tlog says of
the drift without the truth: LOCAL_POSITION_NED - GPS_RAW_INT (SIH's GPS is its truth plus
0.2 m white noise per horizontal axis), both averaged over 8 GPS samples (about 1 s). Printed
per flight and horizontal axis: the correlation of d_hat with that, the RMS of each, and the
same with the velocity-drift gain set to 0 (the filter then has only the commands' model to
tell drift from motion): if the velocity's drift structure carries information on genuine
PX4, the first correlation is clearly positive and above the second.

    python scripts/px4_drift_kf_check.py [--config configs/px4-sih.yaml] [--horizon-s 0.22]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from px4_estimator_fit import DATA, GPS_MEAN_N, arr, gps_local, read  # noqa: E402

from offboard.benchmarks.px4_fit import tlog_messages  # noqa: E402
from offboard.config import default_config_path, load_config  # noqa: E402
from offboard.control import drift_kf  # noqa: E402
from offboard.control.predict import active_accel  # noqa: E402
from offboard.thrust import norm_to_newton  # noqa: E402


def sent_accels(folder: Path, vehicle):
    """(time_boot_ms, a_east, a_north, a_up) of every SET_ATTITUDE_TARGET the daemon sent (in
    the tlog; stamped with its sample's vehicle time): its thrust in Newtons (the daemon's
    thrust map, offboard/thrust.py) along the target attitude's body -z, over the mass, minus
    gravity; the daemon's predictor's history entries (offboard/control/predict.py)."""
    out = []
    sent = tlog_messages(folder / "flight.tlog", ("SET_ATTITUDE_TARGET",))["SET_ATTITUDE_TARGET"]
    for _, _, msg in sent:
        w, x, y, z = msg.q
        f = norm_to_newton(msg.thrust, vehicle) / vehicle.mass_kg
        # NED thrust direction = R(q) (0, 0, -1)
        an = -2.0 * (x * z + w * y) * f
        ae = -2.0 * (y * z - w * x) * f
        ad = -(1.0 - 2.0 * (x * x + y * y)) * f + vehicle.gravity_m_s2
        out.append((float(msg.time_boot_ms), ae, an, -ad))
    return out


def run_filter(lp, cmds, horizon_ms, models):
    """d_hat (NED, per LOCAL_POSITION_NED sample, from the first airborne one); the
    acceleration acting at each sample is the daemon's rule (predict.active_accel)."""
    dt_nom = float(np.median(np.diff(lp[:, 0]))) / 1000.0
    # the filter works in the daemon's ENU: x east, y north, z up
    gains = drift_kf.design(models, dt_nom)
    st, out, t_prev = None, [], None
    for row in lp:
        tb = row[0]
        pos = (row[2], row[1], -row[3])
        vel = (row[5], row[4], -row[6])
        a = active_accel(cmds, tb, horizon_ms)
        if st is None:
            st = drift_kf.initial_state(pos, vel)
        else:
            st = drift_kf.step(st, pos, vel, a, (tb - t_prev) / 1000.0, gains)
        t_prev = tb
        _, _, _, d = drift_kf.outputs(st, gains)
        out.append((d[1], d[0], -d[2]))
    return np.array(out)


def movmean(x, n):
    return np.convolve(x, np.ones(n) / n, "valid")


def check(folder: Path, cfg, horizon_s: float) -> list:
    recs = read(folder / "flight.tlog")
    lp_a, lp = arr(recs, "LOCAL_POSITION_NED", ["time_boot_ms", "x", "y", "z", "vx", "vy", "vz"])
    up = -(lp[:, 3] - lp[0, 3])
    air = np.nonzero(up > 0.3)[0]
    sel = slice(air[0], air[-1] + 1)
    lp_a, lp = lp_a[sel], lp[sel]
    cmds = sent_accels(folder, cfg.vehicle)
    em = cfg.daemon.estimator_model
    k_over_m = tuple(k / cfg.vehicle.mass_kg for k in cfg.vehicle.drag_lin_n_s_m)
    res = []
    local = gps_local(recs, lp_a, lp)
    if local is None:
        raise SystemExit(f"{folder}: no GPS_RAW_INT / GLOBAL_POSITION_INT to compare with")
    g_t, gn, ge = local
    for label, gain_scale in (("model", 1.0), ("gain 0", 0.0)):
        models = drift_kf.axis_models(em, k_over_m, gain_scale)
        d = run_filter(lp, cmds, horizon_s * 1000.0, models)
        row = [label]
        for k, gk in ((0, gn), (1, ge)):
            rep_minus_gps = np.interp(g_t, lp_a, lp[:, 1 + k]) - gk
            dh = np.interp(g_t, lp_a, d[:, k])
            a = movmean(rep_minus_gps - rep_minus_gps.mean(), GPS_MEAN_N)
            b = movmean(dh - dh.mean(), GPS_MEAN_N)
            row.append((float(np.corrcoef(a, b)[0, 1]), float(np.std(a)), float(np.std(b))))
        res.append(row)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=default_config_path("px4-sih.yaml"))
    ap.add_argument("--set", action="append", default=[], help="dotted.key=value override")
    ap.add_argument("--horizon-s", type=float, default=0.22,
                    help="a command's model acceleration acts this long after its sample")
    ap.add_argument("--daemon", type=Path, action="append", default=None)
    args = ap.parse_args(argv)
    cfg = load_config(args.config, args.set)
    if not cfg.daemon.estimator_model.enabled:
        print("daemon.estimator_model.enabled is false in that config", file=sys.stderr)
        return 2
    folders = args.daemon if args.daemon is not None else sorted(DATA.glob("daemon_*"))
    print("flight                  filter   N: corr  std(rep-GPS)  std(d_hat) |  E: corr  std(rep-GPS)  std(d_hat)")
    for f in folders:
        for row in check(f, cfg, args.horizon_s):
            cells = "  |  ".join(f"{c:+.2f}  {a:.3f} m  {b:.3f} m" for c, a, b in row[1:])
            print(f"{f.name:22s}  {row[0]:7s}  {cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
