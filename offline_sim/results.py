"""What a simulated flight gives: the trace arrays assembled from the loop's records, and
their metrics (offline_sim.sim and offline_sim.batch both build them here)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from offboard.control import RbfNetwork
from offboard.metrics import tracking_metrics
from offboard.trajectory import sample_table


@dataclass
class SimResult:
    controller: str
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] = field(repr=False)
    final_position_state: Any = field(repr=False, default=None)
    final_attitude_state: Any = field(repr=False, default=None)


def _assemble(states, pos_rec, att_rec, w_rec, dt, traj) -> dict[str, np.ndarray]:
    t = np.arange(len(states)) * dt
    ref = sample_table(traj, t)[:, 0:3]
    tr: dict[str, np.ndarray] = {"t": t, "state": states, "pos_ref": ref}
    if pos_rec:
        k = np.array([r[0] for r in pos_rec])
        tr["pos_t"] = k * dt
        tr["pos_cmd"] = np.array([tuple(r[1][:4]) for r in pos_rec], dtype=float)
        tr["pos_s"] = np.array([r[2].s for r in pos_rec], dtype=float)
        tr["pos_nn"] = np.array([r[2].nn_out for r in pos_rec], dtype=float)
        tr["pos_sat"] = np.array([r[2].saturated for r in pos_rec], dtype=bool)
    if att_rec:
        k = np.array([r[0] for r in att_rec])
        tr["att_t"] = k * dt
        tr["att_ref"] = np.array([tuple(r[1][:3]) for r in att_rec], dtype=float)
        tr["thrust_cmd"] = np.array([r[1].thrust_n for r in att_rec], dtype=float)
        tr["torque_cmd"] = np.array([r[2] for r in att_rec], dtype=float)
        tr["rotor_sat"] = np.array([r[3] for r in att_rec], dtype=bool)
        tr["att_s"] = np.array([r[4].s for r in att_rec], dtype=float)
        tr["att_nn"] = np.array([r[4].nn_out for r in att_rec], dtype=float)
        tr["att_state_idx"] = k
    if w_rec:
        tr["w_t"] = np.array([r[0] for r in w_rec]) * dt
        tr["pos_w_norm"] = _weight_norms([r[1] for r in w_rec])
        tr["att_w_norm"] = _weight_norms([r[2] for r in w_rec])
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


