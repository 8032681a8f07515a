"""docs/findings.md, finding 1: which model-based term makes mb-tsmc diverge on
configs/paper.yaml. Prints the term-removal table and the magnitudes recorded in the attitude
loop. Run from a checkout: python scripts/finding_mb_tsmc.py

No law is copied. For this process only, the module globals through which the laws call each
other are replaced by wrappers that change one term and call the original:

* ``offboard.control.position.surface_rate_terms`` (called by ``tsmc_core``): the surface rate
  term alpha beta |e|^(beta-1) e_dot, zeroed for one loop;
* ``offboard.control.position.tsmc_core`` (called by ``position_tsmc``) and
  ``offboard.control.attitude.tsmc_core`` (called by ``attitude_tsmc``): the model term
  m0..m2 changed. In the position loop r6..r8 are eta_d_ddot and m = -k/m v - eta_d_ddot; in
  the attitude loop r6..r8 are xi_d_ddot and m = f_xi - xi_d_ddot (f_xi alone when
  ``accel_ff`` is off).

The loops are told apart by the type of the gains the law is called with (PositionGains or
AttitudeGains). Removing the attitude loop's xi_d_ddot is the configuration key
``baselines.attitude_reference_accel_feedforward=false``, not a wrapper.

The wrappers act only on the Python path: the closed loop is ``offline_sim.sim.run`` (always
Python; ``simulate``/``run_compiled`` would use the numba kernel, which implements ann-tsmc
only and would not see a patched global). Every run checks that the wrappers were called by
both loops, so a law that stops calling through these globals (or a compiled path) stops the
script instead of printing the unpatched figures. If a law's signature loses one of the
parameters the wrappers rely on, the script stops and names it.
"""

from __future__ import annotations

import contextlib
import inspect
from collections import Counter

import numpy as np

import offboard.control.attitude as att_mod
import offboard.control.position as pos_mod
from offboard.config import default_config_path, load_config
from offboard.control.compile import fields_class
from offline_sim.sim import run

PAPER = default_config_path("paper.yaml")
NO_FF = "baselines.attitude_reference_accel_feedforward=false"
# the gains' types as the laws get them in CPython: the slotted twins the wrappers and sim.py
# pass (offboard.control.compile.cpython_fields)
POS, ATT = fields_class(pos_mod.PositionGains), fields_class(att_mod.AttitudeGains)
LOOP = {POS: "position", ATT: "attitude"}

# the originals, as imported (the wrappers call these)
SURFACE_RATE_TERMS = pos_mod.surface_rate_terms
TSMC_CORE = pos_mod.tsmc_core
assert att_mod.tsmc_core is TSMC_CORE, "attitude_tsmc no longer calls position.tsmc_core"


def _index(fn, names: list[str]) -> list[int]:
    params = list(inspect.signature(fn).parameters)
    missing = [n for n in names if n not in params]
    if missing:
        raise SystemExit(f"{fn.__module__}.{fn.__qualname__} no longer has the parameters {missing}")
    return [params.index(n) for n in names]


R6 = _index(TSMC_CORE, ["r6", "r7", "r8"])          # the reference acceleration
M0 = _index(TSMC_CORE, ["m0", "m1", "m2"])          # the model term
E0 = _index(TSMC_CORE, ["e0", "e1", "e2", "d0", "d1", "d2"])
_index(SURFACE_RATE_TERMS, ["gn", "e0", "e1", "e2", "d0", "d1", "d2"])


# model-term changes: (gains, m, r6..r8) -> new m
def _no_eta_d_ddot(gn, m, r):
    """position: m = -k/m v - eta_d_ddot -> -k/m v"""
    return tuple(mi + ri for mi, ri in zip(m, r))


def _no_f_xi(gn, m, r):
    """attitude: m = f_xi - xi_d_ddot -> -xi_d_ddot (f_xi - 0 -> 0 with the feed-forward off)"""
    return tuple(-ri for ri in r) if gn.accel_ff else (0.0, 0.0, 0.0)


# name: (loops whose surface rate term is removed, {loop: model-term change}, config overrides)
CASES = {
    "everything (as the paper has it)": ((), {}, []),
    "the attitude loop's rate term removed": ((ATT,), {}, []),
    "the position loop's rate term removed": ((POS,), {}, []),
    "both loops' rate terms removed": ((ATT, POS), {}, []),
    "the attitude loop's f_xi removed": ((), {ATT: _no_f_xi}, []),
    "the position loop's eta_d_ddot removed": ((), {POS: _no_eta_d_ddot}, []),
    "the attitude loop's xi_d_ddot removed": ((), {}, [NO_FF]),
    "xi_d_ddot removed, attitude rate term kept, f_xi removed as well": ((), {ATT: _no_f_xi}, [NO_FF]),
}


@contextlib.contextmanager
def patched(rate_off=(), model=None, record=None):
    """The laws with the terms of one case changed, for the duration of the block. Yields a
    Counter of the wrapped tsmc_core calls per loop ('position', 'attitude'). ``record``: a
    list that gets (e0, e1, rate term 0, rate term 1, r6, r7) per attitude call."""
    model = model or {}
    calls: Counter = Counter()

    def surface_rate_terms(gn, *a):
        if type(gn) in rate_off:
            return 0.0, 0.0, 0.0
        return SURFACE_RATE_TERMS(gn, *a)

    def tsmc_core(gn, *a):
        t = type(gn)
        calls[LOOP[t]] += 1
        if record is not None and t is ATT:
            e0, e1, e2, d0, d1, d2 = (a[i - 1] for i in E0)
            k = SURFACE_RATE_TERMS(gn, e0, e1, e2, d0, d1, d2)
            record.append((e0, e1, k[0], k[1], a[R6[0] - 1], a[R6[1] - 1]))
        change = model.get(t)
        if change is not None:
            a = list(a)
            m = change(gn, tuple(a[i - 1] for i in M0), tuple(a[i - 1] for i in R6))
            for i, v in zip(M0, m):
                a[i - 1] = v
        return TSMC_CORE(gn, *a)

    pos_mod.surface_rate_terms = surface_rate_terms
    pos_mod.tsmc_core = tsmc_core
    att_mod.tsmc_core = tsmc_core
    try:
        yield calls
    finally:
        pos_mod.surface_rate_terms = SURFACE_RATE_TERMS
        pos_mod.tsmc_core = TSMC_CORE
        att_mod.tsmc_core = TSMC_CORE


def fly(rate_off=(), model=None, overrides=(), record=None):
    """mb-tsmc on paper.yaml (Python loop) with one case's terms changed: the run's metrics."""
    cfg = load_config(PAPER, list(overrides))
    with patched(rate_off, model, record) as calls:
        res = run(cfg, "mb-tsmc")
    if not (calls["position"] and calls["attitude"]):
        raise SystemExit(f"the wrapped laws were not called by both loops ({dict(calls)}): "
                         "the run did not go through the patched Python laws")
    return res.metrics


def main() -> None:
    print("| mb-tsmc on paper.yaml, with | diverged | at [s] | tilt max [rad] | pos RMS [m] |")
    print("|---|---|---|---|---|")
    for name, (rate_off, model, overrides) in CASES.items():
        m = fly(rate_off, model, overrides)
        rms = "-" if m["diverged"] else f"{m['pos_rms_3d_m']:.4f}"
        print(f"| {name} | {'yes' if m['diverged'] else 'no'} | {m['sim_s']:.3f} | {m['tilt_max_rad']:.3f} | {rms} |")

    # the attitude loop's terms per step, as the paper has it
    rec: list = []
    m = fly(record=rec)
    a = np.array(rec)
    cfg = load_config(PAPER)
    t = np.arange(len(a)) / cfg.attitude_controller.rate_hz
    em = cfg.attitude_controller.e_min
    print(f"\nmb-tsmc diverged: {m['diverged']} at {m['sim_s']:.3f} s; "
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
