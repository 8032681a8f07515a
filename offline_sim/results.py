"""What a simulated flight starts from and gives: the scenario's initial state, the trace
arrays assembled from the loop's records, and their metrics (offline_sim.sim and
offline_sim.batch both take them from here)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from offboard.control import RbfNetwork
from offboard.metrics import tracking_metrics
from offboard.trajectory import sample_table


def _steps(rate_hz: float, plant_hz: float) -> int:
    return max(1, int(round(plant_hz / rate_hz)))


class LoopTiming(NamedTuple):
    """The closed loop's timing (offline_sim.sim's model, in whole plant steps)."""
    dt: float            # the plant step [s]
    n: int               # the scenario's plant steps
    pos_every: int       # plant steps per position law period
    att_every: int       # plant steps per attitude law period
    dt_pos: float        # the position law period [s]
    dt_att: float        # the attitude law period [s]
    check_every: int     # plant steps between the divergence checks (10 ms)
    n_link: int          # the link delay [plant steps]
    n_tel: int           # the telemetry delay [plant steps]


def loop_timing(cfg) -> LoopTiming:
    """The closed loop's timing of ``cfg`` (:class:`LoopTiming`)."""
    plant_hz = cfg.sim.plant_rate_hz
    dt = 1.0 / plant_hz
    pos_every = _steps(cfg.position_controller.rate_hz, plant_hz)
    att_every = _steps(cfg.attitude_controller.rate_hz, plant_hz)
    return LoopTiming(dt, int(round(cfg.scenario.duration_s * plant_hz)), pos_every, att_every,
                      pos_every * dt, att_every * dt, _steps(100.0, plant_hz),
                      int(round(cfg.sim.link_delay_s * plant_hz)),
                      int(round(cfg.sim.telemetry_delay_s * plant_hz)))


def initial_state(cfg) -> tuple:
    ini = cfg.scenario.initial
    return tuple(ini.pos_m) + tuple(ini.vel_m_s) + tuple(ini.euler_rad) + tuple(ini.euler_rate_rad_s)


@dataclass
class SimResult:
    controller: str
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] = field(repr=False)
    final_position_state: Any = field(repr=False, default=None)
    final_attitude_state: Any = field(repr=False, default=None)


def trace_dict(states, dt, traj, pk, P, ak, A, wk, Wn) -> dict[str, np.ndarray]:
    """sim.py's trace arrays from the records: position-law rows P at steps pk (roll, pitch,
    yaw, thrust, s x3, nn x3, saturated), attitude-law rows A at steps ak (roll, pitch, yaw
    reference, thrust, torque x3, rotor saturated, s x3, nn x3), weight norms Wn (position,
    attitude) at steps wk."""
    t = np.arange(len(states)) * dt
    tr: dict[str, np.ndarray] = {"t": t, "state": states, "pos_ref": sample_table(traj, t)[:, 0:3]}
    if len(pk):
        tr["pos_t"] = pk * dt
        tr["pos_cmd"] = P[:, 0:4].copy()
        tr["pos_s"] = P[:, 4:7].copy()
        tr["pos_nn"] = P[:, 7:10].copy()
        tr["pos_sat"] = P[:, 10] != 0.0
    if len(ak):
        tr["att_t"] = ak * dt
        tr["att_ref"] = A[:, 0:3].copy()
        tr["thrust_cmd"] = A[:, 3].copy()
        tr["torque_cmd"] = A[:, 4:7].copy()
        tr["rotor_sat"] = A[:, 7] != 0.0
        tr["att_s"] = A[:, 8:11].copy()
        tr["att_nn"] = A[:, 11:14].copy()
        tr["att_state_idx"] = ak
    if len(wk):
        tr["w_t"] = wk * dt
        tr["pos_w_norm"] = Wn[:, 0].copy()
        tr["att_w_norm"] = Wn[:, 1].copy()
    return tr


def _assemble(states, pos_rec, att_rec, w_rec, dt, traj) -> dict[str, np.ndarray]:
    """trace_dict from sim.py's records (flat tuples: the step k, then trace_dict's row)."""
    P = np.array([r[1:] for r in pos_rec], dtype=float).reshape(len(pos_rec), 11)
    A = np.array([r[1:] for r in att_rec], dtype=float).reshape(len(att_rec), 14)
    Wn = np.column_stack([_weight_norms([r[1] for r in w_rec]), _weight_norms([r[2] for r in w_rec])])
    return trace_dict(states, dt, traj, np.array([r[0] for r in pos_rec], dtype=int), P,
                      np.array([r[0] for r in att_rec], dtype=int), A,
                      np.array([r[0] for r in w_rec], dtype=int), Wn)


def _weight_norms(ws) -> np.ndarray:
    if not ws or not isinstance(ws[0], tuple) or not ws[0] or not isinstance(ws[0][0], tuple):
        return np.zeros(len(ws))
    # identical objects repeat while the weights are frozen: compute each once
    norms: dict[int, float] = {}
    for w in ws:
        if id(w) not in norms:
            norms[id(w)] = RbfNetwork.norm(w)
    return np.array([norms[id(w)] for w in ws], dtype=float)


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
    nn_pos = np.linalg.norm(tr["pos_nn"], axis=1) if "pos_nn" in tr else None
    return tracking_metrics(t, st[:, 0:3], tr["pos_ref"],
                            window_start_s=cfg.scenario.metrics_start_s, tilt=tilt, nn_pos=nn_pos,
                            diverged=diverged, sim_s=sim_s, wall_s=wall, **att_kw)


