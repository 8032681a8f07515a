"""docs/findings.md, finding 1: which model-based term makes mb-tsmc diverge on
configs/paper.yaml. Prints the term-removal table and the magnitudes recorded in the attitude
loop. Run from a checkout: python scripts/finding_mb_tsmc.py

It takes one term out at a time from copies of the two laws' sources (text replacement, then
the copy replaces the class in offboard.control for this process only). If a law's source
has changed so that a replaced line is gone, it stops and names the line.
"""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np

import offboard.control as oc
from offboard.config import default_config_path, load_config
from offline_sim.sim import run

SRC = Path(oc.__file__).parent
ATT = (SRC / "attitude.py").read_text()
POS = (SRC / "position.py").read_text()
PAPER = default_config_path("paper.yaml")
A_LINE = "y0, y1, y2 = f0 - fr_dd + r0, f1 - fp_dd + r1, f2 - fy_dd + r2"
P_LINES = [f"y{i} = -km[{i}] * v[{i}] - ad[{i}] + r{i}" for i in range(3)]
CASES = {
    "everything (as the paper has it)": ([], []),
    "attitude rate term removed": ([(A_LINE, "y0, y1, y2 = f0 - fr_dd, f1 - fp_dd, f2 - fy_dd")], []),
    "position rate term removed": ([], [(p, p.replace(f" + r{i}", "")) for i, p in enumerate(P_LINES)]),
    "both rate terms removed": ([(A_LINE, "y0, y1, y2 = f0 - fr_dd, f1 - fp_dd, f2 - fy_dd")],
                                [(p, p.replace(f" + r{i}", "")) for i, p in enumerate(P_LINES)]),
    "attitude f_xi removed": ([(A_LINE, "y0, y1, y2 = - fr_dd + r0, - fp_dd + r1, - fy_dd + r2")], []),
    "position eta_d_ddot removed": ([], [(p, p.replace(f" - ad[{i}]", "")) for i, p in enumerate(P_LINES)]),
    "attitude xi_d_ddot removed": ([(A_LINE, "y0, y1, y2 = f0 + r0, f1 + r1, f2 + r2")], []),
    "attitude xi_d_ddot and f_xi removed": ([(A_LINE, "y0, y1, y2 = r0, r1, r2")], []),
}


def _load(name: str, src: str, extra: dict | None = None):
    mod = types.ModuleType(f"offboard.control.{name}")
    mod.__package__ = "offboard.control"
    mod.__dict__.update(extra or {})
    exec(compile(src, f"<{name} copy>", "exec"), mod.__dict__)
    return mod


def _patched(src: str, reps) -> str:
    for old, new in reps:
        if old not in src:
            raise SystemExit(f"the law's source no longer has: {old}")
        src = src.replace(old, new)
    return src


def main() -> None:
    orig = oc.AttitudeTsmc, oc.PositionTsmc
    print("| mb-tsmc on paper.yaml, with | diverged | at [s] | tilt max [rad] | pos RMS [m] |")
    print("|---|---|---|---|---|")
    for name, (a, p) in CASES.items():
        oc.AttitudeTsmc = _load("att_copy", _patched(ATT, a)).AttitudeTsmc
        oc.PositionTsmc = _load("pos_copy", _patched(POS, p)).PositionTsmc
        m = run(load_config(PAPER), "mb-tsmc").metrics
        rms = "-" if m["diverged"] else f"{m['pos_rms_3d_m']:.4f}"
        print(f"| {name} | {'yes' if m['diverged'] else 'no'} | {m['sim_s']:.3f} | {m['tilt_max_rad']:.3f} | {rms} |")
    oc.AttitudeTsmc, oc.PositionTsmc = orig

    # the attitude loop's terms per step, as the paper has it
    rec: list = []
    line = next(ln for ln in ATT.splitlines() if ln.strip() == A_LINE)
    indent = line[:len(line) - len(line.lstrip())]
    rec_line = A_LINE + f"\n{indent}REC.append((e0, e1, r0, r1, fr_dd, fp_dd))"
    oc.AttitudeTsmc = _load("att_rec", _patched(ATT, [(A_LINE, rec_line)]), {"REC": rec}).AttitudeTsmc
    res = run(load_config(PAPER), "mb-tsmc")
    oc.AttitudeTsmc = orig[0]
    a = np.array(rec)
    t = np.arange(len(a)) * 1e-3
    em = load_config(PAPER).attitude_controller.e_min
    print(f"\nmb-tsmc diverged: {res.metrics['diverged']} at {res.metrics['sim_s']:.3f} s; "
          f"{len(a)} attitude steps, |e| < e_min on {int((np.abs(a[:, 0:2]) < em).sum())} roll/pitch samples")
    print("| window [s] | max |rate term| r / p [rad/s2] | max |xi_d_ddot| r / p [rad/s2] | min |e| r / p [rad] |")
    print("|---|---|---|---|")
    for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, 1.2), (1.2, 1.4), (1.4, 1.5)):
        b = a[(t >= lo) & (t < hi)]
        if len(b):
            mx = np.abs(b).max(axis=0)
            mn = np.abs(b).min(axis=0)
            print(f"| {lo:.1f}-{hi:.1f} | {mx[2]:.3g} / {mx[3]:.3g} | {mx[4]:.3g} / {mx[5]:.3g} | {mn[0]:.2g} / {mn[1]:.2g} |")


if __name__ == "__main__":
    main()
