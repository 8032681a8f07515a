"""Monte Carlo robustness runs on the batched simulator (``offboard montecarlo``).

Every member is the base configuration plus a list of ``--set`` overrides drawn from the
``montecarlo`` section's ranges; the member's configuration is built from exactly those
strings, so a printed worst case reproduces with ``offboard sim --config FILE --set ...``.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from offboard.config import config_from_dict
from offboard.plots import _plt

from .batch import run_many, run_plan


def _fmt(v: float) -> str:
    return repr(float(v))


def read_raw(path) -> dict:
    """The YAML mapping of ``path`` (None = the bundled flight.yaml), as load_config reads it."""
    from offboard.config import default_config_path
    p = Path(path) if path is not None else default_config_path()
    return yaml.safe_load(p.read_text()) or {}


def draw_overrides(cfg, n: int, seed: int) -> list[list[str]]:
    """n lists of ``key=value`` strings drawn from ``cfg.montecarlo`` (deterministic in seed)."""
    mc = cfg.montecarlo
    rng = np.random.default_rng(seed)
    plant_hz = cfg.sim.plant_rate_hz

    def u(lo_hi, size=None):
        lo, hi = lo_hi
        return rng.uniform(lo, hi, size) if hi > lo else np.full(size if size else (), lo)

    # the scales (drawn in this order), each written unless its range is exactly 1
    scales = (("plant.mass_scale", mc.mass_scale), ("plant.inertia_scale", mc.inertia_scale),
              ("plant.drag_scale", mc.drag_scale),
              ("scenario.disturbance.scale", mc.disturbance_scale))
    drawn = [u(r, n) for _, r in scales]
    link = np.round(u(mc.link_delay_s, n) * plant_hz) / plant_hz
    gust = u(mc.gust_std_m_s2, n)
    gust_seed = rng.integers(0, 2 ** 31 - 1, n)
    pos_off = rng.uniform(-1.0, 1.0, (n, 3)) * mc.initial_pos_offset_m
    eul_off = rng.uniform(-1.0, 1.0, (n, 2)) * mc.initial_euler_offset_rad
    ini = cfg.scenario.initial
    out = []
    for i in range(n):
        s = [f"{key}={_fmt(v[i])}" for (key, (lo, hi)), v in zip(scales, drawn)
             if hi > lo or lo != 1.0]
        if mc.link_delay_s[1] > 0.0:
            s.append(f"sim.link_delay_s={_fmt(link[i])}")
        if mc.gust_std_m_s2[1] > 0.0:
            g = _fmt(gust[i])
            s.append(f"scenario.disturbance.gusts.std_m_s2=[{g}, {g}, {g}]")
            s.append(f"scenario.disturbance.gusts.tau_s={_fmt(mc.gust_tau_s)}")
            s.append(f"scenario.disturbance.gusts.seed={int(gust_seed[i])}")
        if mc.initial_pos_offset_m > 0.0:
            p = [_fmt(a + b) for a, b in zip(ini.pos_m, pos_off[i])]
            s.append(f"scenario.initial.pos_m=[{', '.join(p)}]")
        if mc.initial_euler_offset_rad > 0.0:
            e = [_fmt(ini.euler_rad[0] + eul_off[i, 0]), _fmt(ini.euler_rad[1] + eul_off[i, 1]),
                 _fmt(ini.euler_rad[2])]
            s.append(f"scenario.initial.euler_rad=[{', '.join(e)}]")
        out.append(s)
    return out


def member_configs(raw: dict, base_overrides: Sequence[str], member_overrides: Sequence[Sequence[str]]):
    return [config_from_dict(raw, list(base_overrides) + list(m)) for m in member_overrides]


def torque_tv_rp(m: dict) -> float:
    """max(roll, pitch) torque total variation of one member's metrics (inf when missing)."""
    tv = m.get("torque_tv_nm_s")
    if not tv or tv[0] is None or tv[1] is None:
        return math.inf
    return max(tv[0], tv[1])


def pos_rms(m: dict) -> float:
    v = m.get("pos_rms_3d_m")
    return math.inf if v is None or m.get("diverged") else v


def success(m: dict, bound: float) -> bool:
    return (not m.get("diverged")) and m.get("pos_rms_3d_m") is not None and m["pos_rms_3d_m"] < bound


def _stats(values: list[float]) -> dict[str, Any]:
    a = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"count": 0}
    return {"count": int(a.size), "min": float(a.min()), "p05": float(np.percentile(a, 5)),
            "median": float(np.median(a)), "mean": float(a.mean()),
            "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def set_line(overrides: Sequence[str]) -> str:
    return " ".join(f"--set '{o}'" if (" " in o or "[" in o) else f"--set {o}" for o in overrides)


@dataclass
class McResult:
    summary: dict[str, Any]
    metrics: list[dict]
    overrides: list[list[str]]


def run_montecarlo(config_path, n: int, seed: int, base_overrides: Sequence[str] = (),
                   workers: int | None = None, client=None, threads: int | None = None) -> McResult:
    raw = read_raw(config_path)
    cfg = config_from_dict(raw, base_overrides)
    ovs = draw_overrides(cfg, n, seed)
    cfgs = member_configs(raw, base_overrides, ovs)
    t0 = time.perf_counter()
    metrics = run_many(cfgs, workers=workers, client=client, threads=threads)
    wall = time.perf_counter() - t0
    # what run_many used: local processes and threads per process (Dask: threads per part)
    procs, threads = run_plan(workers, threads, client)
    sim_total = float(sum(m["sim_s"] or 0.0 for m in metrics))
    bound = cfg.montecarlo.success_pos_rms_m
    ok = [success(m, bound) for m in metrics]
    rms = [m.get("pos_rms_3d_m") for m in metrics]
    tilt = [m.get("tilt_max_rad") for m in metrics]
    tv = [torque_tv_rp(m) for m in metrics]
    order = sorted(range(n), key=lambda i: (not metrics[i]["diverged"], -pos_rms(metrics[i])))
    base_cmd = f"offboard sim --config {config_path if config_path else 'configs/flight.yaml'}"
    if base_overrides:
        base_cmd += " " + set_line(base_overrides)

    def case(i):
        m = metrics[i]
        return {"member": i, "diverged": m["diverged"], "pos_rms_3d_m": m.get("pos_rms_3d_m"),
                "tilt_max_rad": m.get("tilt_max_rad"), "torque_tv_roll_pitch_nm_s": tv[i]
                if math.isfinite(tv[i]) else None,
                "overrides": ovs[i], "command": f"{base_cmd} {set_line(ovs[i])}".strip()}

    worst_tv = sorted(range(n), key=lambda i: -tv[i])[:3]
    worst_tilt = sorted(range(n), key=lambda i: -(tilt[i] if tilt[i] is not None else math.inf))[:3]
    summary = {
        "config": str(config_path) if config_path else "configs/flight.yaml (bundled)",
        "base_overrides": list(base_overrides),
        "n": n, "seed": seed,
        "ranges": {k: (list(v) if isinstance(v, tuple) else v)
                   for k, v in vars(cfg.montecarlo).items() if k not in ("n", "seed")},
        "throughput_vehicle_s_per_s": sim_total / wall if wall > 0 else None,
        "wall_s": wall, "sim_s_total": sim_total,
        "workers": procs if client is None else "dask",
        "threads": threads,
        "cpu_count": os.cpu_count(),
        "success_bound_pos_rms_m": bound,
        "success_rate": float(np.mean(ok)),
        "diverged": int(sum(1 for m in metrics if m["diverged"])),
        "stats": {"pos_rms_3d_m": _stats(rms), "tilt_max_rad": _stats(tilt),
                  "torque_tv_roll_pitch_nm_s": _stats(tv),
                  "torque_tv_nm_s": {ax: _stats([(m.get("torque_tv_nm_s") or [None] * 3)[j] for m in metrics])
                                     for j, ax in enumerate(("roll", "pitch", "yaw"))}},
        "worst_pos_rms": [case(i) for i in order[:5]],
        "worst_torque_tv": [case(i) for i in worst_tv],
        "worst_tilt": [case(i) for i in worst_tilt],
        "members": [{"member": i, "overrides": ovs[i], "success": ok[i],
                     **{k: metrics[i].get(k) for k in ("pos_rms_3d_m", "pos_max_3d_m", "tilt_max_rad",
                                                       "torque_tv_nm_s", "saturation_frac", "diverged", "sim_s")}}
                    for i in range(n)],
    }
    return McResult(summary, metrics, ovs)


def write_outputs(res: McResult, out: Path, plots: bool = True) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(res.summary, indent=2) + "\n")
    files = ["summary.json"]
    if plots:
        try:
            plt = _plt()
        except ImportError:
            return files
        ms = res.metrics
        fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
        series = [([m["pos_rms_3d_m"] for m in ms if m.get("pos_rms_3d_m") is not None], "pos_rms_3d_m [m]"),
                  ([m["tilt_max_rad"] for m in ms if m.get("tilt_max_rad") is not None], "tilt_max_rad [rad]"),
                  ([torque_tv_rp(m) for m in ms if math.isfinite(torque_tv_rp(m))],
                   "max(roll, pitch) torque_tv_nm_s [N m/s]")]
        for ax, (vals, label) in zip(axs, series):
            ax.hist(vals, bins=max(5, min(40, len(vals) // 2 or 1)), color="tab:blue", alpha=0.8)
            ax.set_xlabel(label)
            ax.set_ylabel("members")
        bound = res.summary["success_bound_pos_rms_m"]
        axs[0].axvline(bound, color="tab:red", ls="--", label=f"success bound {bound:g} m")
        axs[0].legend(fontsize=8)
        fig.suptitle(f"Monte Carlo: {res.summary['n']} members, seed {res.summary['seed']}, "
                     f"success {100 * res.summary['success_rate']:.1f} %")
        fig.tight_layout()
        fig.savefig(out / "histograms.png", dpi=110)
        plt.close(fig)
        files.append("histograms.png")
    return files
