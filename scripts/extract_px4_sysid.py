#!/usr/bin/env python3
"""Extract, from the genuine PX4 SIH identification tlog, the streams the inner-loop fit needs
(tests/data/px4_sih_sysid_streams.npz; provenance in tests/data/SOURCES.md): the fit phases
(roll and pitch steps, roll and pitch chirps, each with its settle) with 0.5 s before.

    python scripts/extract_px4_sysid.py [TLOG] [OUT]
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from offboard.benchmarks.px4_fit import (DEFAULT_TLOG, BUNDLED, FIT_PHASES, SETTLE_S,  # noqa: E402
                                         phase_windows, read_tlog)


def main(argv):
    src = Path(argv[1]) if len(argv) > 1 else DEFAULT_TLOG
    out = Path(argv[2]) if len(argv) > 2 else BUNDLED
    d = read_tlog(src)
    ph = phase_windows(d["marks"])
    spans = [(ph[a][0] - 0.5, min(ph[b][1], ph[b][0] + SETTLE_S) + 0.5) for a, b, _, _ in FIT_PHASES]

    def keep(t):
        m = np.zeros(len(t), bool)
        for a, b in spans:
            m |= (t >= a) & (t <= b)
        return m
    a, s, lp = keep(d["att_t"]), keep(d["sp_t"]), keep(d["lp_t"])
    np.savez_compressed(out, att_t=d["att_t"][a], att=d["att"][a].astype(np.float32),
                        sp_t=d["sp_t"][s], sp_q=d["sp_q"][s].astype(np.float32),
                        sp_thrust=d["sp_thrust"][s].astype(np.float32), lp_t=d["lp_t"][lp],
                        lp_v=d["lp_v"][lp].astype(np.float32), marks=d["marks"])
    print(f"{out}: {out.stat().st_size} bytes, {a.sum()} ATTITUDE, {s.sum()} SET_ATTITUDE_TARGET, "
          f"{lp.sum()} LOCAL_POSITION_NED")


if __name__ == "__main__":
    main(sys.argv)
