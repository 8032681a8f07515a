#!/usr/bin/env python3
"""The SITL's prediction of the genuine PX4 SIH daemon flights (issue 14, item 3), per noise
seed: the SITL with configs/px4-sih.yaml's SITL sections and the recorded daemon sections
(tests/px4_recorded.py) flying each recorded folder's arguments
(tests/data/px4_sih_daemon_flights.json) in one process, in simulation time, as
tests/sitl/test_px4_closed_loop_prediction.py does. Prints per folder and seed the position
RMS (3-D and E/N/U, telemetry, tracking window), the east/north error spectrum's peak above
0.5 Hz and the share of the power above 0.5 Hz, and the attitude-target RMS, beside PX4's.

    python scripts/px4_closed_loop_prediction.py [--seeds 1,2,3] [--folder NAME ...] [--set K=V ...]

``--set sitl.noise.enabled=false`` flies without the estimator model (the truth reported).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.px4_recorded import RECORDED, fly_recorded  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="1,2,3", help="sitl.noise seeds (default %(default)s)")
    ap.add_argument("--folder", action="append", default=None, help="a recorded folder's name")
    ap.add_argument("--set", action="append", default=[], dest="sets", metavar="K=V")
    args = ap.parse_args(argv)
    rec_all = RECORDED
    folders = args.folder or [k for k in rec_all if not k.startswith("_")]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    for name in folders:
        rec = rec_all[name]
        print(f"\n# {name} ({' '.join(rec['sets']) or 'default'}): PX4 pos RMS {rec['pos_rms_3d_m']:.3f} m, "
              f"peak E/N {rec['peak_hz'][0]:.2f} / {rec['peak_hz'][1]:.2f} Hz, share above 0.5 Hz "
              f"{100 * rec['frac_above_0p5hz'][0]:.0f} / {100 * rec['frac_above_0p5hz'][1]:.0f} %")
        print("seed  rc  pos_rms_m  vs_PX4  E/N/U_rms_m            peak_E/N_Hz  above0.5Hz_E/N  att_rms_r/p_rad")
        rms = []
        for s in seeds:
            rc, m, spec = fly_recorded(list(rec["sets"]) + [f"sitl.noise.seed={s}"] + args.sets)
            if m is None:
                print(f"{s:4d}  {rc:2d}  (flight failed)")
                continue
            rms.append(m["pos_rms_3d_m"])
            xyz = " / ".join(f"{x:.3f}" for x in m["pos_rms_xyz_m"])
            att = " / ".join(f"{x:.3f}" for x in m.get("att_rms_rad", [float("nan")] * 2))
            print(f"{s:4d}  {rc:2d}  {m['pos_rms_3d_m']:9.3f}  {100 * (m['pos_rms_3d_m'] / rec['pos_rms_3d_m'] - 1):+5.0f} %  "
                  f"{xyz:21s}  {spec[0][0]:.2f} / {spec[1][0]:.2f}  {100 * spec[0][1]:5.0f} / {100 * spec[1][1]:3.0f} %    {att}")
        if rms:
            med = float(np.median(rms))
            print(f"median pos RMS {med:.3f} m ({100 * (med / rec['pos_rms_3d_m'] - 1):+.0f} % of PX4's)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
