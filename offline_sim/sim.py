"""The in-process closed loop: plant (eqs. 1-2) + attitude law + position law, no network.

Timing model (all in simulation time, integer plant steps):
* the plant steps at ``sim.plant_rate_hz`` with fixed-step RK4, input and disturbance held;
* the attitude law runs every ``plant_rate / attitude_controller.rate_hz`` steps on the true
  state (it is onboard), the position law every ``plant_rate / position_controller.rate_hz``
  steps on the state of ``sim.telemetry_delay_s`` ago;
* the sliding-mode laws (PositionTsmc, AttitudeTsmc) are called as their law functions
  (``position_tsmc``, ``attitude_tsmc``, floats in, as the compiled kernel calls them), the
  loop holding their weight columns and command filter state; any other law through its
  ``step`` with measurements as plain tuples laid out as PositionMeas / AttitudeMeas;
* the position law's output reaches the attitude law ``sim.link_delay_s`` later (before the
  first one arrives the attitude law holds a level hover command).
Delays are rounded to whole plant steps.

The loop only stores references to immutable tuples; arrays are assembled afterwards.
"""

from __future__ import annotations

import gc
import math
import time
from collections import deque
from typing import Any

import numpy as np

from offboard.control import (AttitudeThrustCmd, AttitudeTsmc, PositionTsmc, attitude, position,
                              build_attitude_law, build_position_law)
from offboard.control.attitude import AttitudeLawState
from offboard.control.inline import cpython
from offboard.control.position import PositionLawState
from offboard.trajectory import make_trajectory

from plant_sitl.disturbance import Disturbance
from plant_sitl.dynamics import mix_rotors, mixer_geometry, plant_constants, plant_params, rk4_step

from .results import SimResult, _assemble, _metrics, initial_state, loop_timing

_new = tuple.__new__   # NamedTuple construction without the Python-level __new__


def run(cfg, controller: str = "ann-tsmc") -> SimResult:
    """Simulate ``cfg.scenario`` with ``controller``; returns metrics and the trace."""
    dt, n, pos_every, att_every, dt_pos, dt_att, check_every, n_link, n_tel = loop_timing(cfg)

    pos_law = build_position_law(controller, cfg.position_controller, cfg.vehicle, cfg.baselines)
    # the onboard attitude law believes the nominal airframe (plant values without the scales)
    att_law = build_attitude_law(controller, cfg.attitude_controller, cfg.plant, cfg.baselines)
    P = plant_params(cfg.plant)
    pc = plant_constants(P)      # rk4_step called directly: no partial's C-level call per step
    rk4 = cpython(rk4_step)      # each law with the laws it calls expanded (inline.py)
    geo = tuple(mixer_geometry(P))   # an exact tuple: CPython unpacks it without an iterator
    traj = make_trajectory(cfg.scenario.trajectory)
    dist = Disturbance(cfg.scenario.disturbance, dt)

    x = initial_state(cfg)
    pstate = pos_law.initial_state()
    astate = att_law.initial_state()
    pos_step = pos_law.step
    att_step = att_law.step
    # the sliding-mode laws (PositionTsmc, AttitudeTsmc, every variant) are called as their
    # law functions, as the compiled kernel calls them (offline_sim/kernel.py): the loop adapts
    # the weight columns in the wrapper's lists (LawBuffers) and holds the command filter's
    # state in locals, and makes the law states at the end; the other laws through step()
    pos_fn = att_fn = None
    if isinstance(pos_law, PositionTsmc):
        pos_fn, pg, pb = cpython(position.position_tsmc), pos_law.gains_slots, pos_law.buffers
        pb.load(pstate[0])
        pb.holds = None          # the loop owns the lists from here
        pw0, pw1, pw2, pz, pphi = pb.w0, pb.w1, pb.w2, pb.z, pb.phi
    if isinstance(att_law, AttitudeTsmc):
        att_fn, ag, ab = cpython(attitude.attitude_tsmc), att_law.gains_slots, att_law.buffers
        ab.load(astate[0])
        ab.holds = None
        aw0, aw1, aw2, az, aphi = ab.w0, ab.w1, ab.w2, ab.z, ab.phi
        fm = att_law.filter.matrix(dt_att)
        f0 = f1 = f2 = f3 = f4 = f5 = 0.0
        primed = False           # the filter starts on the first command
    # attitude_controller.law px4: PX4's inner loop gives the rotors' wrench (its own allocation
    # and SIH's motors), not a torque for the plus mixer
    wrench = getattr(att_law, "gives_wrench", False)
    # the command the attitude law follows: (roll, pitch, yaw, thrust, yaw rate)
    cur_cmd = (0.0, 0.0, traj(0.0).yaw_rad, cfg.vehicle.mass_kg * cfg.vehicle.gravity_m_s2, 0.0)
    queue: deque = deque()
    u = (0.0, 0.0, 0.0, 0.0, 0.0)

    st_buf = []
    st_ext = st_buf.append
    hist = deque(maxlen=n_tel + 1) if n_tel else None   # recent states, for telemetry delay
    pos_rec = []     # (k, roll, pitch, yaw, thrust, s x3, nn x3, saturated)
    att_rec = []     # (k, roll, pitch, yaw, thrust reference, torque x3, rotor_sat, s x3, nn x3)
    w_rec = []       # (k, position weights, attitude weights) every 10 ms, for Figs. 2-3
    pos_app = pos_rec.append
    att_app = att_rec.append
    diverged = False
    k_end = n
    pos_cnt = 0
    att_cnt = 0
    chk_cnt = 0
    # keep this shape: the per-step cost is the product's speed bar
    # the loop allocates only acyclic tuples: the cyclic GC would rescan the growing trace
    gc_was_enabled = gc.isenabled()
    gc.disable()
    t0 = time.perf_counter()
    dtab = dist.table(n)
    try:
        for k in range(n):
            st_ext(x)
            if hist is not None:
                hist.append(x)
            t = k * dt
            if pos_cnt == 0:
                pos_cnt = pos_every
                xs = x if hist is None else hist[0]
                ref = traj(t)
                if pos_fn is not None:
                    (rp0, rp1, rp2), (rv0, rv1, rv2), (ra0, ra1, ra2), yaw, yaw_rate = ref
                    roll, pitch, ut, s0, s1, s2, n0, n1, n2, sat, _ = pos_fn(
                        pg, pw0, pw1, pw2, pz, pphi, xs[0], xs[1], xs[2], xs[3], xs[4], xs[5],
                        rp0, rp1, rp2, rv0, rv1, rv2, ra0, ra1, ra2, yaw, dt_pos, True)
                    cmd = (roll, pitch, yaw, ut, yaw_rate)
                    pos_app((k, roll, pitch, yaw, ut, s0, s1, s2, n0, n1, n2, sat))
                else:
                    cmd, pstate, (s, nn, sat) = pos_step(pstate, (xs[0:3], xs[3:6], xs[8]), ref, dt_pos)
                    pos_app((k, *cmd[:4], *s, *nn, sat))
                if n_link:
                    queue.append((k + n_link, cmd))
                else:
                    cur_cmd = cmd
            pos_cnt -= 1
            if n_link:
                while queue and queue[0][0] <= k:
                    cur_cmd = queue.popleft()[1]
            if att_cnt == 0:
                att_cnt = att_every
                rd, pd, yd, thr, yr = cur_cmd
                if att_fn is not None:
                    if not primed:
                        f0, f1, f2, f3, f4, f5 = attitude.filter_start(rd, pd, yd)
                        primed = True
                    (tau0, tau1, tau2, s0, s1, s2, n0, n1, n2, _, _, f0, f1, f2, f3, f4, f5) = att_fn(
                        ag, aw0, aw1, aw2, az, aphi, fm, x[6], x[7], x[8], x[9], x[10], x[11],
                        rd, pd, yd, yr, f0, f1, f2, f3, f4, f5, dt_att, True)
                    ut, uph, uth, ups, ob, rsat = mix_rotors(geo, thr, tau0, tau1, tau2)
                    u = (ut, uph, uth, ups, ob)
                    att_app((k, rd, pd, yd, thr, tau0, tau1, tau2, rsat, s0, s1, s2, n0, n1, n2))
                else:
                    tau, astate, (s, nn, asat) = att_step(astate, (x[6:9], x[9:12]),
                                                          _new(AttitudeThrustCmd, cur_cmd), dt_att)
                    if wrench:
                        u = (tau[0], tau[1], tau[2], tau[3], 0.0)
                        rsat = asat
                        tau = tau[1:]
                    else:
                        ut, uph, uth, ups, ob, rsat = mix_rotors(geo, thr, tau[0], tau[1], tau[2])
                        u = (ut, uph, uth, ups, ob)
                    att_app((k, rd, pd, yd, thr, *tau, rsat, *s, *nn))
            att_cnt -= 1
            x = rk4(pc, dt, x, u, dtab[k])
            if chk_cnt == 0:
                chk_cnt = check_every
                w_rec.append((k, pstate[0] if pos_fn is None else pb.weights(),
                              astate[0] if att_fn is None else ab.weights()))
                r = traj(t + dt)[0]
                ex, ey, ez = x[0] - r[0], x[1] - r[1], x[2] - r[2]
                e2 = ex * ex + ey * ey + ez * ez
                if not (e2 <= 100.0) or not (math.cos(x[6]) * math.cos(x[7]) >= 0.0) \
                        or not all(map(math.isfinite, x)):
                    diverged = True
                    k_end = k + 1
                    break
            chk_cnt -= 1
    except (OverflowError, ValueError, ZeroDivisionError):
        diverged = True
        k_end = k
    finally:
        if gc_was_enabled:
            gc.enable()
    if pos_fn is not None:
        pstate = _new(PositionLawState, (pb.weights(),))
    if att_fn is not None:
        astate = _new(AttitudeLawState, (ab.weights(), (f0, f1, f2, f3, f4, f5), primed))
    st_ext(x)
    wall = time.perf_counter() - t0
    trace = _assemble(np.array(st_buf, dtype=float), pos_rec, att_rec, w_rec, dt, traj)
    if trace["state"].size and not np.all(np.isfinite(trace["state"])):
        diverged = True
    metrics = _metrics(trace, cfg, diverged, wall, k_end * dt)
    return SimResult(controller, metrics, trace, pstate, astate)


BACKENDS = ("auto", "python", "jit")


def compiled_unavailable(cfg, controller: str = "ann-tsmc") -> str | None:
    """Why :func:`run_compiled` cannot run this, or None when it can."""
    from offboard.control.compile import numba_available
    if not numba_available():
        return "numba is not installed (pip install '.[fast]')"
    if controller != "ann-tsmc":
        return f"the compiled loop implements ann-tsmc only (got {controller!r})"
    if cfg.attitude_controller.law != "tsmc":
        return "the compiled loop implements the sliding-mode attitude law only " \
               f"(attitude_controller.law {cfg.attitude_controller.law!r})"
    return None


def run_compiled(cfg, controller: str = "ann-tsmc") -> tuple[Any, float]:
    """The same closed loop as :func:`run`, stepped by the compiled kernel of
    :mod:`offline_sim.kernel` as a batch of one (numba, extra ``fast``).

    It implements the same expressions in the same order (tests/batch/test_equivalence.py
    pins it to :func:`run`: flight.yaml within 1e-9 on every trace and metric; paper.yaml's
    sign() chattering within 1 % on the metrics). Returns (result, load_s): ``load_s`` is the
    time taken to load (or, the first time on a machine, compile) the kernel, spent before
    the loop's clock starts, as an interpreter's start-up is; ``wall_s`` in the metrics counts
    the trajectory tables and the loop.
    """
    from dataclasses import replace

    from .batch import BatchSim
    why = compiled_unavailable(cfg, controller)
    if why:
        raise ValueError(why)
    t0 = time.perf_counter()
    # a few steps of the same configuration: the same argument types, so the same machine code
    sc = cfg.scenario
    tiny = replace(cfg, scenario=replace(sc, duration_s=min(sc.duration_s, 0.05),
                                         metrics_start_s=0.0))
    BatchSim([tiny], controller).run("trace", backend="jit")
    load_s = time.perf_counter() - t0
    return BatchSim([cfg], controller).run("trace", backend="jit")[0], load_s


def simulate(cfg, controller: str = "ann-tsmc", backend: str = "auto") -> tuple[Any, str, float]:
    """Run with ``backend`` 'python' (:func:`run`), 'jit' (:func:`run_compiled`) or 'auto'
    (jit where it can run, else python). Returns (result, backend used, kernel load seconds)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS} (got {backend!r})")
    why = None if backend == "python" else compiled_unavailable(cfg, controller)
    if why and backend == "jit":
        raise ValueError(f"backend 'jit': {why}")
    if backend == "python" or why:
        return run(cfg, controller), "python", 0.0
    result, load_s = run_compiled(cfg, controller)
    return result, "jit", load_s
