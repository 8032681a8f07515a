"""The in-process closed loop: plant (eqs. 1-2) + attitude law + position law, no network.

Timing model (all in simulation time, integer plant steps):
* the plant steps at ``sim.plant_rate_hz`` with fixed-step RK4, input and disturbance held;
* the attitude law runs every ``plant_rate / attitude_controller.rate_hz`` steps on the true
  state (it is onboard), the position law every ``plant_rate / position_controller.rate_hz``
  steps on the state of ``sim.telemetry_delay_s`` ago;
* the position law's output reaches the attitude law ``sim.link_delay_s`` later (before the
  first one arrives the attitude law holds a level hover command).
Delays are rounded to whole plant steps.

The loop only stores references to immutable tuples; arrays are assembled afterwards.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.control import (AttitudeMeas, AttitudeThrustCmd, PositionMeas, RbfNetwork,
                              build_attitude_law, build_position_law)
from offboard.metrics import tracking_metrics
from offboard.trajectory import make_trajectory

from .disturbance import Disturbance
from .dynamics import Rk4Plant, mix, plant_params


@dataclass
class SimResult:
    controller: str
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] = field(repr=False)
    final_position_state: Any = field(repr=False, default=None)
    final_attitude_state: Any = field(repr=False, default=None)


def initial_state(cfg) -> tuple:
    ini = cfg.scenario.initial
    return tuple(ini.pos_m) + tuple(ini.vel_m_s) + tuple(ini.euler_rad) + tuple(ini.euler_rate_rad_s)


def _steps(rate_hz: float, plant_hz: float) -> int:
    return max(1, int(round(plant_hz / rate_hz)))


def run(cfg, controller: str = "ann-tsmc") -> SimResult:
    """Simulate ``cfg.scenario`` with ``controller``; returns metrics and the trace."""
    sim = cfg.sim
    plant_hz = sim.plant_rate_hz
    dt = 1.0 / plant_hz
    n = int(round(cfg.scenario.duration_s * plant_hz))
    pos_every = _steps(cfg.position_controller.rate_hz, plant_hz)
    att_every = _steps(cfg.attitude_controller.rate_hz, plant_hz)
    dt_pos = pos_every * dt
    dt_att = att_every * dt
    n_link = int(round(sim.link_delay_s * plant_hz))
    n_tel = int(round(sim.telemetry_delay_s * plant_hz))
    check_every = _steps(100.0, plant_hz)

    pos_law = build_position_law(controller, cfg.position_controller, cfg.vehicle, cfg.baselines)
    # the onboard attitude law believes the nominal airframe (plant values without the scales)
    att_law = build_attitude_law(controller, cfg.attitude_controller, cfg.plant, cfg.baselines)
    P = plant_params(cfg.plant)
    plant_step = Rk4Plant(P, dt).step
    traj = make_trajectory(cfg.scenario.trajectory)
    dist = Disturbance(cfg.scenario.disturbance, dt)
    dist_at = dist.at
    dist_active = dist.active
    zero_d = (0.0,) * 6

    x = initial_state(cfg)
    pstate = pos_law.initial_state()
    astate = att_law.initial_state()
    pos_step = pos_law.step
    att_step = att_law.step
    cur_cmd = AttitudeThrustCmd(0.0, 0.0, traj(0.0).yaw_rad, cfg.vehicle.mass_kg * cfg.vehicle.gravity_m_s2)
    queue: deque = deque()
    u = (0.0, 0.0, 0.0, 0.0, 0.0)

    states = [None] * (n + 1)
    pos_rec = []     # (k, ref, cmd, diag, weights)
    att_rec = []     # (k, cmd, torque, rotor_sat, diag, weights)
    pos_app = pos_rec.append
    att_app = att_rec.append
    diverged = False
    k_end = n
    pos_cnt = 0
    att_cnt = 0
    chk_cnt = 0
    # keep this shape: the per-step cost is the product's speed bar
    t0 = time.perf_counter()
    try:
        for k in range(n):
            states[k] = x
            t = k * dt
            if pos_cnt == 0:
                pos_cnt = pos_every
                xs = x if n_tel == 0 else states[k - n_tel if k >= n_tel else 0]
                ref = traj(t)
                cmd, pstate, pdiag = pos_step(pstate, PositionMeas(xs[0:3], xs[3:6], xs[8]), ref, dt_pos)
                pos_app((k, ref, cmd, pdiag, pstate[0]))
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
                tau, astate, adiag = att_step(astate, AttitudeMeas(x[6:9], x[9:12]), cur_cmd, dt_att)
                u, rsat = mix(P, cur_cmd.thrust_n, tau[0], tau[1], tau[2])
                att_app((k, cur_cmd, tau, rsat, adiag, astate[0]))
            att_cnt -= 1
            x = plant_step(x, u, dist_at(k, t) if dist_active else zero_d)
            if chk_cnt == 0:
                chk_cnt = check_every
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
    states[k_end] = x
    wall = time.perf_counter() - t0
    trace = _assemble(states[:k_end + 1], pos_rec, att_rec, dt, traj)
    if trace["state"].size and not np.all(np.isfinite(trace["state"])):
        diverged = True
    metrics = _metrics(trace, cfg, diverged, wall, k_end * dt)
    return SimResult(controller, metrics, trace, pstate, astate)


def _assemble(states, pos_rec, att_rec, dt, traj) -> dict[str, np.ndarray]:
    st = np.array(states, dtype=float)
    t = np.arange(len(states)) * dt
    ref = np.array([traj(ti)[0] for ti in t], dtype=float) if len(t) else np.zeros((0, 3))
    tr: dict[str, np.ndarray] = {"t": t, "state": st, "pos_ref": ref}
    if pos_rec:
        k = np.array([r[0] for r in pos_rec])
        tr["pos_t"] = k * dt
        tr["pos_ref_at_step"] = np.array([r[1][0] for r in pos_rec], dtype=float)
        tr["pos_cmd"] = np.array([tuple(r[2][:4]) for r in pos_rec], dtype=float)
        tr["pos_s"] = np.array([r[3].s for r in pos_rec], dtype=float)
        tr["pos_nn"] = np.array([r[3].nn_out for r in pos_rec], dtype=float)
        tr["pos_sat"] = np.array([r[3].saturated for r in pos_rec], dtype=bool)
        tr["pos_w_norm"] = _weight_norms([r[4] for r in pos_rec])
    if att_rec:
        k = np.array([r[0] for r in att_rec])
        tr["att_t"] = k * dt
        tr["att_ref"] = np.array([tuple(r[1][:3]) for r in att_rec], dtype=float)
        tr["thrust_cmd"] = np.array([r[1].thrust_n for r in att_rec], dtype=float)
        tr["torque_cmd"] = np.array([r[2] for r in att_rec], dtype=float)
        tr["rotor_sat"] = np.array([r[3] for r in att_rec], dtype=bool)
        tr["att_s"] = np.array([r[4].s for r in att_rec], dtype=float)
        tr["att_nn"] = np.array([r[4].nn_out for r in att_rec], dtype=float)
        tr["att_w_norm"] = _weight_norms([r[5] for r in att_rec])
        tr["att_state_idx"] = k
    return tr


def _weight_norms(ws) -> np.ndarray:
    if not ws or not isinstance(ws[0], tuple) or not ws[0] or not isinstance(ws[0][0], tuple):
        return np.zeros(len(ws))
    # identical objects repeat while the weights are frozen: compute each once
    cache: dict[int, float] = {}
    out = np.empty(len(ws))
    for i, w in enumerate(ws):
        key = id(w)
        v = cache.get(key)
        if v is None:
            v = cache[key] = RbfNetwork.norm(w)
        out[i] = v
    return out


def _metrics(tr, cfg, diverged: bool, wall: float, sim_s: float) -> dict[str, Any]:
    st = tr["state"]
    t = tr["t"]
    tilt = np.arccos(np.clip(np.cos(st[:, 6]) * np.cos(st[:, 7]), -1.0, 1.0)) if len(st) else None
    att_kw = {}
    if "att_t" in tr:
        idx = tr["att_state_idx"]
        att_kw = dict(att=st[idx, 6:9], att_ref=tr["att_ref"], att_t=tr["att_t"], ctrl_t=tr["att_t"],
                      torque=tr["torque_cmd"], thrust=tr["thrust_cmd"], rotor_sat=tr["rotor_sat"],
                      nn_att=np.linalg.norm(tr["att_nn"], axis=1))
    m = tracking_metrics(t, st[:, 0:3], tr["pos_ref"], window_start_s=cfg.scenario.metrics_start_s,
                         tilt=tilt, nn_pos=np.linalg.norm(tr["pos_nn"], axis=1) if "pos_nn" in tr else None,
                         diverged=diverged, sim_s=sim_s, wall_s=wall, **att_kw)
    return m


def run_config(cfg, controllers=None):
    """Run several controllers on the same scenario; returns {name: SimResult}."""
    from offboard.control import CONTROLLERS
    out = {}
    for c in controllers or CONTROLLERS:
        out[c] = run(cfg, c)
    return out
