"""Gain search (``offboard tune``): PSO or GA over both loops' gains, boundary layers and RBF
adaptation gains, each candidate scored on a Monte Carlo batch with the batched simulator.

Search space (per loop, position and attitude): alpha, beta, c1, c2 for the horizontal /
roll-pitch axes and for the vertical / yaw axis, the boundary-layer ``eps`` and ``rbf.gamma``:
20 dimensions. Positive values are searched in log space within [baseline / span, baseline x
span], beta linearly; every range is clipped to the configuration schema's bounds, so every
candidate is a configuration the loader accepts.

Objectives (over the candidate's Monte Carlo batch; a diverged member scores +1000):
* ``worst``    max pos_rms_3d_m + torque_weight x max roll/pitch torque_tv_nm_s (acceptance)
* ``tracking`` mean pos_rms_3d_m
* ``torque``   mean of max(roll, pitch) torque_tv_nm_s

``budget`` counts single-vehicle simulations spent by the search (candidates x batch size);
the baseline and held-out evaluations are reported separately.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from operator import attrgetter
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from offboard.config import AttitudeControllerConfig, PositionControllerConfig, RbfConfig, config_from_dict, dump_config
from offboard.plots import _plt

from .batch import run_many
from .montecarlo import draw_overrides, member_configs, pos_rms, read_raw, torque_tv_rp

PENALTY = 1000.0
OBJECTIVES = ("worst", "tracking", "torque")


@dataclasses.dataclass(frozen=True)
class Dim:
    key: str            # dotted config key
    axes: tuple[int, ...] | None   # which elements of a 3-vector (None: scalar)
    lo: float
    hi: float
    log: bool


def _field_bounds(cls, name: str) -> tuple[float, float, bool, bool]:
    m = next(f for f in dataclasses.fields(cls) if f.name == name).metadata
    lo = m.get("gt") if m.get("gt") is not None else m.get("ge")
    hi = m.get("lt") if m.get("lt") is not None else m.get("le")
    return (lo if lo is not None else -math.inf, hi if hi is not None else math.inf,
            m.get("gt") is not None, m.get("lt") is not None)


def search_space(cfg, span: float = 3.0) -> list[Dim]:
    dims = []
    for loop, cls in (("position_controller", PositionControllerConfig),
                      ("attitude_controller", AttitudeControllerConfig)):
        lc = getattr(cfg, loop)
        for name in ("alpha", "beta", "c1", "c2"):
            base = getattr(lc, name)
            blo, bhi, open_lo, open_hi = _field_bounds(cls, name)
            for axes in ((0, 1), (2,)):
                v = base[axes[0]]
                if name == "beta":
                    lo, hi, log = max(0.2, blo + 1e-3), min(0.95, bhi - 1e-3), False
                else:
                    v = v if v > 0 else 0.1
                    lo, hi, log = v / span, v * span, True
                    lo = max(lo, blo * (1 + 1e-9) if open_lo else blo, 1e-9)
                    hi = min(hi, bhi)
                dims.append(Dim(f"{loop}.{name}", axes, lo, hi, log))
        blo, bhi, _, _ = _field_bounds(cls, "eps")
        dims.append(Dim(f"{loop}.eps", None, max(lc.eps / span, blo + 1e-9), min(lc.eps * span, bhi), True))
        g = lc.rbf.gamma if lc.rbf.gamma > 0 else 1.0
        blo, bhi, _, _ = _field_bounds(RbfConfig, "gamma")
        dims.append(Dim(f"{loop}.rbf.gamma", None, max(g / span, 1e-6), min(g * span, bhi), True))
    return dims


def _to_unit(d: Dim, v: float) -> float:
    if d.log:
        return (math.log(v) - math.log(d.lo)) / (math.log(d.hi) - math.log(d.lo))
    return (v - d.lo) / (d.hi - d.lo)


def _from_unit(d: Dim, u: float) -> float:
    u = min(1.0, max(0.0, u))
    if d.log:
        return math.exp(math.log(d.lo) + u * (math.log(d.hi) - math.log(d.lo)))
    return d.lo + u * (d.hi - d.lo)


def baseline_vector(cfg, dims: Sequence[Dim]) -> np.ndarray:
    out = []
    for d in dims:
        node = attrgetter(d.key)(cfg)        # the value at the dotted key
        v = node[d.axes[0]] if d.axes is not None else node
        out.append(min(1.0, max(0.0, _to_unit(d, v))))
    return np.array(out)


def candidate_overrides(cfg, dims: Sequence[Dim], u: np.ndarray) -> list[str]:
    """``--set`` strings for the unit-cube point ``u`` (3-vectors assembled from their axes)."""
    vecs: dict[str, list[float]] = {}
    out = []
    for d, ui in zip(dims, u):
        v = float(_from_unit(d, float(ui)))
        v = float(f"{v:.6g}")                      # readable YAML; still inside the bounds
        v = min(d.hi, max(d.lo, v))
        if d.axes is None:
            out.append(f"{d.key}={v!r}")
        else:
            if d.key not in vecs:
                vecs[d.key] = list(attrgetter(d.key)(cfg))
            for a in d.axes:
                vecs[d.key][a] = v
    for k, vec in vecs.items():
        out.append(f"{k}=[{', '.join(repr(x) for x in vec)}]")
    return out


def score(metrics: Sequence[dict], objective: str, torque_weight: float) -> float:
    nd = sum(1 for m in metrics if m["diverged"] or m.get("pos_rms_3d_m") is None)
    if nd:
        return PENALTY * nd
    rms = [pos_rms(m) for m in metrics]
    tv = [torque_tv_rp(m) for m in metrics]
    if objective == "worst":
        return max(rms) + torque_weight * max(tv)
    if objective == "tracking":
        return float(np.mean(rms))
    if objective == "torque":
        return float(np.mean(tv))
    raise ValueError(f"objective must be one of {OBJECTIVES}")


class Progress:
    """A plain stderr progress bar (no dependency)."""

    def __init__(self, total: int, stream=sys.stderr, width: int = 30):
        self.total = max(1, total)
        self.stream = stream
        self.width = width
        self.t0 = time.perf_counter()

    def update(self, done: int, best: float) -> None:
        f = min(1.0, done / self.total)
        n = int(round(f * self.width))
        el = time.perf_counter() - self.t0
        self.stream.write(f"\r[{'#' * n}{'-' * (self.width - n)}] {done}/{self.total} sims  "
                          f"best {best:.6g}  {el:.0f} s")
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def evaluate(raw, base_overrides, cands: Sequence[Sequence[str]], mc_overrides, objective,
             torque_weight, workers=None, client=None, threads=None) -> list[tuple[float, list[dict]]]:
    """Score every candidate (a list of --set strings) on the Monte Carlo members, in one run."""
    cfgs = [cfg for c in cands for cfg in member_configs(raw, [*base_overrides, *c], mc_overrides)]
    ms = run_many(cfgs, workers=workers, client=client, threads=threads)
    k = len(mc_overrides)
    parts = [ms[i * k:(i + 1) * k] for i in range(len(cands))]
    return [(score(part, objective, torque_weight), part) for part in parts]


def search(objective: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, n_cand: int,
           pop: int, method: str, rng: np.random.Generator) -> tuple[np.ndarray, float, float]:
    """Minimise ``objective`` over the unit cube [0, 1]^D with PSO or GA (the search of
    :func:`tune`, which calls it with the Monte Carlo objective; any objective will do).

    ``objective(U)`` scores each row of U (one generation, shape (m, D)) and returns m values;
    ``x0`` (the baseline) is the first member of the first generation; ``n_cand`` candidates
    are evaluated in all, at most ``pop`` per generation. Returns (best point, its value, the
    value at x0).
    """
    if method not in ("pso", "ga"):
        raise ValueError("method must be 'pso' or 'ga'")
    D = len(x0)
    best_u, best_f = np.array(x0, dtype=float), math.inf

    def run_gen(U: np.ndarray) -> np.ndarray:
        nonlocal best_u, best_f
        f = np.asarray(objective(U), dtype=float)
        i = int(np.argmin(f))
        if f[i] < best_f:
            best_f, best_u = float(f[i]), U[i].copy()
        return f

    # initial population: the baseline plus random points (the baseline's score comes first)
    P = max(2, min(pop, n_cand))
    U = rng.uniform(0.0, 1.0, (P, D))
    U[0] = x0
    f = run_gen(U)
    baseline = float(f[0])
    remaining = n_cand - P
    if method == "pso":
        V = rng.normal(0.0, 0.1, (P, D))
        pbest, pf = U.copy(), f.copy()
        w, c1, c2 = 0.7, 1.5, 1.5
        while remaining >= 1:
            m = min(P, remaining)
            g = pbest[int(np.argmin(pf))]
            r1, r2 = rng.uniform(size=(P, D)), rng.uniform(size=(P, D))
            V = w * V + c1 * r1 * (pbest - U) + c2 * r2 * (g - U)
            V = np.clip(V, -0.3, 0.3)
            # reflecting walls: clipping to the wall (as before issue 15) piles the swarm
            # up on it, and the search then stalls there (0.2 away from a known optimum)
            X = U + V
            lo, hi = X < 0.0, X > 1.0
            U = np.clip(np.where(lo, -X, np.where(hi, 2.0 - X, X)), 0.0, 1.0)
            V = np.where(lo | hi, -V, V)
            idx = np.arange(P)[:m] if m == P else rng.choice(P, m, replace=False)
            fn = run_gen(U[idx])
            for j, i in enumerate(idx):
                if fn[j] < pf[i]:
                    pf[i], pbest[i] = fn[j], U[i].copy()
            remaining -= m
    else:   # GA: tournament selection, blend crossover, Gaussian mutation, elitism of 2
        popU, popf = U.copy(), f.copy()
        sigma = 0.15
        while remaining >= 1:
            m = min(P - 2, remaining) if P > 2 else min(P, remaining)
            kids = []
            for _ in range(m):
                a = rng.choice(P, 2, replace=False)
                b = rng.choice(P, 2, replace=False)
                pa = popU[a[np.argmin(popf[a])]]
                pb = popU[b[np.argmin(popf[b])]]
                lam = rng.uniform(-0.25, 1.25, D)
                child = pa + lam * (pb - pa)
                mask = rng.uniform(size=D) < 0.3
                child = child + mask * rng.normal(0.0, sigma, D)
                kids.append(np.clip(child, 0.0, 1.0))
            K = np.array(kids)
            fk = run_gen(K)
            allU = np.vstack([popU, K])
            allf = np.concatenate([popf, fk])
            keep = np.argsort(allf)[:P]
            popU, popf = allU[keep], allf[keep]
            sigma = max(0.03, sigma * 0.95)
            remaining -= m
    return best_u, best_f, baseline


def tune(config_path, method: str = "pso", budget: int = 2000, seed: int = 0,
         base_overrides: Sequence[str] = (), objective: str = "worst", torque_weight: float = 0.001,
         mc_n: int = 16, heldout_n: int = 64, heldout_seed: int | None = None, pop: int = 12,
         span: float = 3.0, workers=None, client=None, progress: bool = True,
         threads=None) -> dict[str, Any]:
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}")
    raw = read_raw(config_path)
    cfg = config_from_dict(raw, base_overrides)
    dims = search_space(cfg, span)
    rng = np.random.default_rng(seed)
    mc = draw_overrides(cfg, mc_n, seed)
    hseed = heldout_seed if heldout_seed is not None else seed + 1000003
    hmc = draw_overrides(cfg, heldout_n, hseed)
    x0 = baseline_vector(cfg, dims)
    n_cand = max(1, budget // mc_n)
    pop = max(2, min(pop, n_cand))
    t0 = time.perf_counter()
    bar = Progress(n_cand * mc_n) if progress else None
    history: list[dict] = []
    used = 0

    def run_gen(U: np.ndarray) -> np.ndarray:
        nonlocal used
        cands = [candidate_overrides(cfg, dims, u) for u in U]
        res = evaluate(raw, base_overrides, cands, mc, objective, torque_weight, workers, client, threads)
        f = np.array([r[0] for r in res])
        used += len(U) * mc_n
        best = min(float(f.min()), history[-1]["best"] if history else math.inf)
        history.append({"sims": used, "gen_best": float(f.min()), "best": best,
                        "gen_median": float(np.median(f))})
        if bar:
            bar.update(used, best)
        return f

    best_u, best_f, baseline_search = search(run_gen, x0, n_cand, pop, method, rng)
    if bar:
        bar.close()
    search_wall = time.perf_counter() - t0
    best_ov = candidate_overrides(cfg, dims, best_u)
    # held-out batch (a different seed): baseline (no override) and best

    def heldout(obj: str):
        return evaluate(raw, base_overrides, [[], best_ov], hmc, obj, torque_weight, workers,
                        client, threads)
    t1 = time.perf_counter()
    held = heldout(objective)
    acc = heldout("worst") if objective != "worst" else held
    held_wall = time.perf_counter() - t1
    best_cfg = config_from_dict(raw, list(base_overrides) + best_ov)
    result = {
        "config": str(config_path) if config_path else "configs/flight.yaml (bundled)",
        "method": method, "seed": seed, "budget": budget, "objective": objective,
        "torque_weight": torque_weight, "mc_n_search": mc_n, "heldout_n": heldout_n,
        "heldout_seed": hseed, "population": pop, "span": span,
        "sims_search": used, "sims_heldout": 2 * heldout_n * (1 if objective == "worst" else 2),
        "search_wall_s": search_wall, "heldout_wall_s": held_wall,
        "search_space": [dataclasses.asdict(d) for d in dims],
        "objective_values": {
            "baseline_search": baseline_search, "best_search": best_f,
            "baseline_heldout": held[0][0], "best_heldout": held[1][0],
            "acceptance_baseline_heldout": acc[0][0], "acceptance_best_heldout": acc[1][0],
            "heldout_improvement": (1.0 - held[1][0] / held[0][0]) if held[0][0] > 0 else None,
        },
        "heldout_detail": {
            name: {"worst_pos_rms_3d_m": max(pos_rms(m) for m in ms),
                   "worst_torque_tv_roll_pitch_nm_s": max(torque_tv_rp(m) for m in ms),
                   "diverged": sum(1 for m in ms if m["diverged"])}
            for name, (_, ms) in (("baseline", held[0]), ("best", held[1]))},
        "best_overrides": best_ov,
        "history": history,
    }
    result["_best_cfg"] = best_cfg
    return result


def write_outputs(result: dict, out_yaml: Path, command: str, plots: bool = True) -> list[str]:
    """best YAML (full effective config, header comment), tune.json beside it, convergence.png."""
    out_yaml.parent.mkdir(parents=True, exist_ok=True)
    cfg = result.pop("_best_cfg")
    ov = result["objective_values"]
    header = [
        "# Gains found by `offboard tune` on the batched simulator (offline_sim.batch).",
        f"# command: {command}",
        f"# method {result['method']}, seed {result['seed']}, budget {result['budget']} sims "
        f"({result['sims_search']} used), objective '{result['objective']}' "
        f"(torque weight {result['torque_weight']:g}), search batch {result['mc_n_search']} members",
        f"# objective on the search batch: baseline {ov['baseline_search']:.6g}, best {ov['best_search']:.6g}",
        f"# held-out batch ({result['heldout_n']} members, seed {result['heldout_seed']}): "
        f"baseline {ov['baseline_heldout']:.6g}, best {ov['best_heldout']:.6g}"
        + (f" ({100 * ov['heldout_improvement']:.1f} % lower)" if ov["heldout_improvement"] is not None else ""),
        "# acceptance objective = worst pos_rms_3d_m + 0.001 x worst roll/pitch torque_tv_nm_s over the batch",
        "# changed keys: " + "; ".join(result["best_overrides"]),
        "",
    ]
    out_yaml.write_text("\n".join(header) + dump_config(cfg))
    tj = out_yaml.parent / "tune.json"
    tj.write_text(json.dumps(result, indent=2) + "\n")
    files = [out_yaml.name, "tune.json"]
    if plots:
        try:
            plt = _plt()
        except ImportError:
            return files
        h = result["history"]
        fig, ax = plt.subplots(figsize=(6.5, 4))
        x = [r["sims"] for r in h]
        ax.plot(x, [r["best"] for r in h], "-o", ms=3, label="best so far")
        ax.plot(x, [r["gen_best"] for r in h], ".", alpha=0.6, label="generation best")
        ax.axhline(ov["baseline_search"], color="tab:red", ls="--", label="baseline (search batch)")
        ax.set_xlabel("single-vehicle simulations")
        ax.set_ylabel(f"objective '{result['objective']}'")
        finite = [r["gen_best"] for r in h if r["gen_best"] < PENALTY] + [ov["baseline_search"]]
        if finite:
            ax.set_ylim(0.0, 1.3 * max(finite))
        ax.legend(fontsize=8)
        ax.set_title(f"offboard tune ({result['method']}, seed {result['seed']})")
        fig.tight_layout()
        fig.savefig(out_yaml.parent / "convergence.png", dpi=110)
        plt.close(fig)
        files.append("convergence.png")
    return files
