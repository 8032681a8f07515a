"""The closed loop of :mod:`plant_sitl.sim`, vectorised over a batch of B vehicles (numpy).

``run_batch(cfgs)`` simulates every configuration of ``cfgs`` at once (ann-tsmc in both loops)
and returns, per member, what ``plant_sitl.sim.run(cfg)`` returns for it: the same metrics and,
with ``record="trace"``, the same trace arrays, bit for bit on the configurations tested
(flight.yaml and paper.yaml, 20 s). Bit-exactness matters: with beta < 1 the terminal surface
|e|^beta amplifies a last-bit difference to 1e-6 within seconds. So the operation order of
sim.py and the laws is kept expression by expression, every transcendental function gives the
C library's value (what ``math`` calls; numpy's SIMD exp/power/arcsin/arctan2 differ by an ulp,
see ``LIBM_PATH``), and the RBF input norm is CPython's ``math.hypot`` algorithm, vectorised.

Every numerically relevant value may differ between members: plant truth (mass, inertia,
drag, scales, rotor limits), what the controller believes (vehicle), both laws' gains,
boundary layers, RBF parameters (width, centres, input scales, gamma, leakage, bound,
freeze_when_saturated), torque/thrust/tilt limits, command filter, initial state, disturbance
(scale, sinusoid, wind, gusts with their own seed) and the link and telemetry delays. What
fixes the loop's structure must be shared (loop and plant rates, duration, metric window,
trajectory, switching-function kind, RBF node count and input kind); :func:`check_batchable`
names the first key that differs, and :func:`run_many` groups members by structure.

Two backends give the same bits: the numpy loop here (arrays are (rows, B); the internal plant
state is laid out [pos, euler, vel, euler_rate] so that the RK4 stage increments are two
contiguous blocks) and, when numba is installed (extra ``fast``), the compiled per-member loop
of :mod:`plant_sitl.batch_jit`. Traces are returned in sim.py's layout.

Divergence is checked as in sim.py (every 10 ms: position error > 10 m, tilt > 90 deg or a
non-finite state); a diverged member's trace ends there, and it is parked (reset) so that
it cannot slow the others down. When a single-vehicle run hits a Python floating-point
exception between two checks (math.sin(inf)), its trace ends a few steps earlier than the
batch's; the ``diverged`` flag agrees, the other metrics of such members may not.

``wall_s`` of a batch member is the batch loop's wall time divided by B.
"""

from __future__ import annotations

import functools
import math
import os
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from offboard.control.attitude import AttitudeTsmc
from offboard.control.position import PositionTsmc
from offboard.metrics import METRIC_KEYS, _f, _list
from offboard.schema import to_dict
from offboard.trajectory import make_trajectory, sample_table

from .dynamics import Rk4Plant, plant_params

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_CHUNK = 4096          # = Disturbance._CHUNK: gust draws happen in the same pieces
# sim.py layout [pos, vel, euler, rate] <- internal [pos, euler, vel, rate]
_TO_SIM = np.array([0, 1, 2, 6, 7, 8, 3, 4, 5, 9, 10, 11])

# keys that may differ between the members of one batch (prefix match on dotted keys)
PER_MEMBER_PREFIXES = (
    "vehicle.", "plant.", "scenario.initial.", "scenario.disturbance.",
    "sim.link_delay_s", "sim.telemetry_delay_s",
    "baselines.", "sitl.", "safety.", "daemon.", "montecarlo.",      # not read by the loop
)
_LAW_PER_MEMBER = ("alpha", "beta", "c1", "c2", "eps", "e_min", "literal_signs", "tilt_max_rad",
                   "thrust_min_n", "thrust_max_n", "thrust_xy_margin_n", "command_filter_rad_s",
                   "torque_max_nm", "rbf.width", "rbf.centre_range", "rbf.input_scale",
                   "rbf.gamma", "rbf.leakage", "rbf.e_modification", "rbf.weight_bound",
                   "rbf.freeze_when_saturated")
PER_MEMBER_PREFIXES += tuple(f"{loop}.{k}" for loop in ("position_controller", "attitude_controller")
                             for k in _LAW_PER_MEMBER)


# ---------------------------------------------------------------- libm-exact ufuncs
# numpy's SIMD loops for exp, power, arcsin, arctan2 (and tanh) differ from the C library's
# (what ``math`` calls) by an ulp now and then; with beta < 1 terminal surfaces an ulp grows
# to 1e-6 within seconds. numpy falls back to its scalar loop, which calls libm, when the output
# is not unit-stride: writing into a reversed view gives libm's values. This is probed at
# import; if a numpy version behaves differently the element-wise ``math`` loop is used.

def _rev_out(f):
    empty = np.empty

    def g(*args):
        a0 = args[0]
        n = a0.size if isinstance(a0, np.ndarray) else 0
        if n > 1 and all(isinstance(a, np.ndarray) and a.shape == a0.shape and a.dtype == np.float64
                         and a.flags.c_contiguous for a in args):
            out = empty(n)[::-1]    # 1-D, negative stride: numpy's scalar (libm) loop
            f(*[a.reshape(n) for a in args], out=out)
            return out.reshape(a0.shape)
        arrs = np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in args])
        shape = arrs[0].shape
        n = arrs[0].size
        m = max(n, 2)               # a length-1 array counts as contiguous whatever its stride
        flat = [np.ascontiguousarray(np.resize(a.ravel(), m)) for a in arrs]
        out = empty(m)[::-1]
        f(*flat, out=out)
        return out[:n].reshape(shape)
    return g


def _math_loop(mf):
    def g(*args):
        arrs = np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in args])
        flat = [a.ravel().tolist() for a in arrs]
        return np.array(list(map(mf, *flat)), dtype=float).reshape(arrs[0].shape)
    return g


def _pick(nf, mf, probe_args):
    ref = np.array([mf(*v) for v in zip(*[a.tolist() for a in probe_args])])
    with np.errstate(all="ignore"):
        if np.array_equal(nf(*probe_args), ref):
            LIBM_PATH[nf.__name__] = "numpy"
            return nf
        g = _rev_out(nf)
        if np.array_equal(g(*probe_args), ref):
            LIBM_PATH[nf.__name__] = "numpy-scalar-loop"
            return g
    LIBM_PATH[nf.__name__] = "math-loop"
    return _math_loop(mf)


LIBM_PATH: dict[str, str] = {}     # which implementation each function uses (for reports)


_prng = np.random.default_rng(12345)
_px = _prng.uniform(-4.0, 4.0, 4096)
_py = _prng.uniform(-4.0, 4.0, 4096)
_sin = _pick(np.sin, math.sin, (_px,))
_cos = _pick(np.cos, math.cos, (_px,))
_exp = _pick(np.exp, math.exp, (_px * 100.0 - 300.0,))
_pow = _pick(np.power, lambda a, b: a ** b, (np.abs(_px) * 10.0 ** _prng.uniform(-9, 1, 4096),
                                            _prng.uniform(0.05, 0.999, 4096)))
_asin = _pick(np.arcsin, math.asin, (_px / 4.0,))
_atan2 = _pick(np.arctan2, math.atan2, (_px, _py))
_tanh = _pick(np.tanh, math.tanh, (_px,))
def _two_square(x):
    """(hi, lo) with hi = fl(x x) and hi + lo = x x exactly (Veltkamp-Dekker)."""
    hi = x * x
    c = x * 134217729.0
    xh = c - (c - x)
    xl = x - xh
    lo = xl * xl - (((hi - xh * xh) - xl * xh) - xh * xl)
    return hi, lo


def _hypot_rows(z: np.ndarray) -> np.ndarray:
    """math.hypot(*z[:, b]) for every column b: CPython's vector_norm, vectorised, bit-exact
    (its fma-based error-free products equal these Veltkamp-Dekker ones; its running sums are
    sequential, as numpy's accumulate and axis-0 sums are)."""
    n, B = z.shape
    mx = np.abs(z).max(axis=0)
    _, e = np.frexp(mx)
    scale = np.ldexp(1.0, -e)
    hi, lo = _two_square(z * scale)
    acc = np.empty((n + 1, B))
    acc[0] = 1.0
    acc[1:] = hi
    np.add.accumulate(acc, axis=0, out=acc)          # csum after each element
    y = acc[:-1] - acc[1:]
    y += hi                                           # dl_fast_sum's low parts
    f2 = y.sum(axis=0)
    f1 = lo.sum(axis=0)
    csum = acc[n]
    h = np.sqrt(csum - 1.0 + (f1 + f2))
    hi, lo = _two_square(h)
    s = csum - hi
    f2 += (csum - s) - hi
    f1 -= lo
    x = s - 1.0 + (f1 + f2)
    h = h + x / (2.0 * h)
    r = h / scale
    odd = ~(mx > 0.0) | ~np.isfinite(mx) | (e < -1021)
    if odd.any():
        for b in np.flatnonzero(odd):
            r[b] = math.hypot(*z[:, b].tolist())
    return r



def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    else:
        out[prefix[:-1]] = d
    return out


@functools.lru_cache(maxsize=4096)
def _per_member(key: str) -> bool:
    return any(key == p or key.startswith(p if p.endswith(".") else p + ".") or key == p.rstrip(".")
               for p in PER_MEMBER_PREFIXES)


def check_batchable(cfgs: Sequence) -> None:
    """Raise ValueError naming the first structural key on which the members differ."""
    if not cfgs:
        raise ValueError("empty batch")
    ref = {k: v for k, v in _flatten(to_dict(cfgs[0])).items() if not _per_member(k)}
    for i, c in enumerate(cfgs[1:], 1):
        flat = {k: v for k, v in _flatten(to_dict(c)).items() if not _per_member(k)}
        if flat != ref:
            for k in sorted(set(ref) | set(flat)):
                if ref.get(k) != flat.get(k):
                    raise ValueError(f"batch member {i} differs from member 0 in {k} "
                                     f"({flat.get(k)!r} vs {ref.get(k)!r}): only per-member "
                                     f"values may differ within one batch")


def structure_key(cfg) -> tuple:
    """Members with equal keys can share one batch."""
    return tuple(sorted((k, repr(v)) for k, v in _flatten(to_dict(cfg)).items() if not _per_member(k)))


def _col(values) -> np.ndarray:
    """list over members of scalars or tuples -> (rows, B) float array (rows=1 squeezed)."""
    a = np.array(values, dtype=float)
    return a.T.copy() if a.ndim > 1 else a


def _steps(rate_hz: float, plant_hz: float) -> int:
    return max(1, int(round(plant_hz / rate_hz)))


class _Rbf:
    """Per-member RBF constants, from the laws' own RbfNetwork objects."""

    def __init__(self, nets, dt: float):
        self.nodes = nets[0].nodes
        self.n_in = nets[0].n_inputs
        self.inv_scale = _col([n.inv_scale for n in nets]).reshape(self.n_in, -1)
        self.unit = all(n._unit for n in nets)
        self.neg_k2 = np.array([-n._k2 for n in nets])
        self.lin = _col([n._lin for n in nets]).reshape(self.nodes, -1)
        self.const = _col([n._const for n in nets]).reshape(self.nodes, -1)
        self.g = np.array([n.gamma * dt * n.sign for n in nets])
        self.gdt = np.array([n.gamma * dt for n in nets])
        self.leak = np.array([n.leakage for n in nets])
        self.emod = np.array([n.e_mod for n in nets])
        self.any_forget = bool(np.any(self.leak != 0.0) or np.any(self.emod != 0.0))
        self.active = np.array([n.gamma != 0.0 for n in nets])
        self.bound = np.array([math.inf if n.bound is None else float(n.bound) for n in nets])
        self.bound2 = self.bound * self.bound
        self.any_bound = bool(np.any(np.isfinite(self.bound)))

    def basis(self, z: np.ndarray) -> np.ndarray:
        if not self.unit:
            z = z * self.inv_scale
        s1 = z.sum(axis=0)                      # sequential over rows = Python's sum()
        h = _hypot_rows(z)
        s2 = h * h
        e = self.lin * s1
        e += self.neg_k2 * s2
        e += self.const
        # sim.py: exp(base + a s1 + b) = exp((base + a s1) + b); base + a s1 == a s1 + base
        return _exp(e)

    def update(self, W: np.ndarray, phi: np.ndarray, s: np.ndarray, upd: np.ndarray) -> np.ndarray:
        """One adaptive-law step (RbfNetwork.update) for the members where ``upd``."""
        if self.any_forget:
            forget = self.leak.copy()
            em = self.emod != 0.0
            if em.any():
                forget = np.where(em, forget + self.emod * np.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]), forget)
            decay = np.where(forget != 0.0, np.maximum(1.0 - self.gdt * forget, 0.0), 1.0)
            Wn = W * decay
            upd = upd & ~((forget == 0.0) & ~phi.any(axis=0))
        else:
            Wn = W
            upd = upd & phi.any(axis=0)
        gs = s * self.g                          # g * s[axis]
        Wn = Wn + phi[:, None, :] * gs[None, :, :]
        if self.any_bound:
            sq = Wn * Wn
            S = sq.sum(axis=0)                   # per column, sequential over nodes
            n2 = S[0] + S[1]
            n2 += S[2]
            over = n2 > self.bound2
            if over.any():
                f = np.where(over, self.bound / np.sqrt(np.where(over, n2, 1.0)), 1.0)
                Wn = np.where(over, Wn * f, Wn)
        return np.where(upd, Wn, W)

    @staticmethod
    def norm(W: np.ndarray) -> np.ndarray:
        S = (W * W).sum(axis=0)
        n2 = S[0] + S[1]
        n2 += S[2]
        return np.sqrt(n2)


def _output(W: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """y = W^T phi, (3, B); summed over nodes in order like RbfNetwork.output."""
    return (W * phi[:, None, :]).sum(axis=0)


def _switch(kind: str, s: np.ndarray, inv: np.ndarray) -> np.ndarray:
    if kind == "sign":
        return np.sign(s)
    x = s * inv
    if kind == "sat":
        return np.clip(x, -1.0, 1.0, out=x)
    return _tanh(x)


def _surface(e: np.ndarray, d: np.ndarray, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """s = e_dot + alpha |e|^beta sign(e) (exactly: the sign flip is exact)."""
    t = np.abs(e)
    t = _pow(t, beta)
    t *= alpha
    t *= np.sign(e)
    return d + t


@dataclass
class BatchResult:
    """One member's result, shaped like sim.SimResult (``trace`` is None unless recorded)."""
    controller: str
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] | None = None


class BatchSim:
    """The closed loop for B structurally identical configurations (see the module doc)."""

    def __init__(self, cfgs: Sequence, controller: str = "ann-tsmc", checked: bool = False):
        if controller != "ann-tsmc":
            raise ValueError(f"the batched simulator implements ann-tsmc only (got {controller!r}); "
                             f"use plant_sitl.sim.run for the other controllers")
        cfgs = list(cfgs)
        if not checked:          # run_many has grouped them by structure_key already
            check_batchable(cfgs)
        self.cfgs = cfgs
        self.controller = controller
        c0 = cfgs[0]
        B = self.B = len(cfgs)
        plant_hz = c0.sim.plant_rate_hz
        self.dt = dt = 1.0 / plant_hz
        self.n = int(round(c0.scenario.duration_s * plant_hz))
        self.pos_every = _steps(c0.position_controller.rate_hz, plant_hz)
        self.att_every = _steps(c0.attitude_controller.rate_hz, plant_hz)
        self.dt_pos = self.pos_every * dt
        self.dt_att = self.att_every * dt
        self.check_every = _steps(100.0, plant_hz)
        self.n_link = np.array([int(round(c.sim.link_delay_s * plant_hz)) for c in cfgs])
        self.n_tel = np.array([int(round(c.sim.telemetry_delay_s * plant_hz)) for c in cfgs])
        self.traj = make_trajectory(c0.scenario.trajectory)
        self.window_start_s = c0.scenario.metrics_start_s

        # plant: the same constants as Rk4Plant, per member
        Ps = [plant_params(c.plant) for c in cfgs]
        cs = [Rk4Plant(P, dt)._c for P in Ps]
        (im, g, kx, ky, kz, ijx, ijy, ijz, a1, a2, a3, jr, kp, kq, kr) = (np.array(v) for v in zip(*cs))
        self.im, self.g = im, g
        self.NEGK = np.stack([-kx, -ky, -kz])
        self.IJ = np.stack([ijx, ijy, ijz])
        self.A12 = np.stack([a1, a2])
        self.A3 = a3
        self.JR = jr
        self.KD = np.stack([kp, kq, kr])
        self.kt = np.array([P.thrust_coeff for P in Ps])
        self.kt_l = np.array([P.thrust_coeff * P.arm_length_m for P in Ps])
        self.ktau = np.array([P.torque_coeff for P in Ps])
        self.lo = np.array([P.rotor_thrust_min_n / P.thrust_coeff for P in Ps])
        self.hi = np.array([P.rotor_thrust_max_n / P.thrust_coeff for P in Ps])

        # position law constants (from the law objects, so derived values are identical)
        pls = [PositionTsmc(c.position_controller, c.vehicle, "ann") for c in cfgs]
        self.p_alpha = _col([l.alpha for l in pls])
        self.p_beta = _col([l.beta for l in pls])
        self.p_c1 = _col([l.c1 for l in pls])
        self.p_c2 = _col([l.c2 for l in pls])
        self.p_kind = c0.position_controller.switching
        self.p_inv = np.array([1.0 / c.position_controller.eps for c in cfgs])
        self.p_rbf = _Rbf([l.rbf for l in pls], self.dt_pos)
        self.p_errors = pls[0].errors_input
        self.p_freeze = np.array([l.freeze_when_saturated for l in pls])
        self.p_negm = -np.array([l.mass for l in pls])
        self.p_g = np.array([l.g for l in pls])
        self.p_tmin = np.array([l.thrust_min for l in pls])
        self.p_tmax = np.array([float(l.thrust_max) for l in pls])
        self.p_tmax2 = self.p_tmax * self.p_tmax
        self.p_tmax_fin = np.isfinite(self.p_tmax)
        self.p_margin = np.array([l.xy_margin for l in pls])
        self.p_use_margin = (self.p_margin > 0.0) & self.p_tmax_fin
        self.p_has_tilt = np.array([l.tilt_max is not None for l in pls])
        self.p_tan_tilt = np.array([math.tan(l.tilt_max) if l.tilt_max is not None else 0.0 for l in pls])
        self.hover_thrust = np.array([c.vehicle.mass_kg * c.vehicle.gravity_m_s2 for c in cfgs])

        # attitude law constants
        als = [AttitudeTsmc(c.attitude_controller, c.plant, "ann") for c in cfgs]
        self.a_negJ = -_col([l.J for l in als])
        self.a_alpha = _col([l.alpha for l in als])
        self.a_beta = _col([l.beta for l in als])
        self.a_c1 = _col([l.c1 for l in als])
        self.a_c2 = _col([l.c2 for l in als])
        self.a_kind = c0.attitude_controller.switching
        self.a_inv = np.array([1.0 / c.attitude_controller.eps for c in cfgs])
        self.a_rbf = _Rbf([l.rbf for l in als], self.dt_att)
        self.a_errors = als[0].errors_input
        self.a_freeze = np.array([l.freeze_when_saturated for l in als])
        fm = [l.filter._matrix(self.dt_att) for l in als]
        self.f_m = [np.array(v) for v in zip(*fm)]                # m00, m01, m10, m11
        self.f_negw2 = -np.array([l._w2[0] for l in als])
        self.f_w_2 = np.array([l._w2[1] for l in als])
        self.a_tm = _col([l.torque_max if l.torque_max is not None else (math.inf,) * 3 for l in als])

        # initial state, internal layout
        ini = np.array([tuple(c.scenario.initial.pos_m) + tuple(c.scenario.initial.euler_rad)
                        + tuple(c.scenario.initial.vel_m_s) + tuple(c.scenario.initial.euler_rate_rad_s)
                        for c in cfgs], dtype=float)
        self.X0 = ini.T.copy()
        self._dist_setup(cfgs)

    # ---------------------------------------------------------------- disturbances
    def _dist_setup(self, cfgs) -> None:
        n, dt, B = self.n, self.dt, self.B
        t = np.arange(n) * dt
        self.d_scale = np.array([c.scenario.disturbance.scale for c in cfgs])
        self.d_wind = _col([tuple(c.scenario.disturbance.wind_m_s2) for c in cfgs]).reshape(3, B)
        pamp, aamp = [], []
        sin_tabs: dict[float, np.ndarray] = {}
        pidx, aidx = [], []
        for c in cfgs:
            s = c.scenario.disturbance.sinusoid
            if s is None:
                pamp.append((0.0,) * 3)
                aamp.append((0.0,) * 3)
                pf = af = 0.0
            else:
                pamp.append(tuple(s.pos_amp_m_s2))
                aamp.append(tuple(s.att_amp_rad_s2))
                pf, af = s.pos_freq_rad_s, s.att_freq_rad_s
            for f in (pf, af):
                if f not in sin_tabs:
                    sin_tabs[f] = np.sin(f * t)          # as Disturbance.table
            pidx.append(pf)
            aidx.append(af)
        keys = list(sin_tabs)
        self.sin_tab = np.stack([sin_tabs[k] for k in keys]) if keys else np.zeros((1, n))
        self.d_pidx = np.array([keys.index(f) for f in pidx])
        self.d_aidx = np.array([keys.index(f) for f in aidx])
        self.d_pamp = _col(pamp).reshape(3, B)
        self.d_aamp = _col(aamp).reshape(3, B)
        self.d_active = np.array([c.scenario.disturbance.scale != 0.0 and (
            c.scenario.disturbance.sinusoid is not None or any(c.scenario.disturbance.wind_m_s2)
            or c.scenario.disturbance.gusts is not None) for c in cfgs])
        gm = [i for i, c in enumerate(cfgs) if c.scenario.disturbance.gusts is not None]
        self.g_members = np.array(gm, dtype=int)
        self.g_rngs = []
        if gm:
            a, b, std, st = [], [], [], []
            for i in gm:
                gc = cfgs[i].scenario.disturbance.gusts
                rng = np.random.default_rng(gc.seed)
                aa = math.exp(-dt / gc.tau_s)
                a.append(aa)
                b.append(math.sqrt(1.0 - aa * aa))
                sd = np.asarray(gc.std_m_s2, dtype=float)
                std.append(sd)
                st.append(sd * rng.standard_normal(3))
                self.g_rngs.append(rng)
            self.g_a = np.array(a)
            self.g_b = b
            self.g_std = std
            self.g_state = np.array(st).T.copy()               # (3, G)

    def _gust_chunk(self) -> np.ndarray:
        """The next _CHUNK gust samples (CHUNK, 3, G) of the gust members (Disturbance._fill)."""
        G = len(self.g_members)
        W = np.empty((_CHUNK, 3, G))
        for j, rng in enumerate(self.g_rngs):
            W[:, :, j] = rng.standard_normal((_CHUNK, 3)) * self.g_std[j] * self.g_b[j]
        out = np.empty((_CHUNK, 3, G))
        g = self.g_state
        a = self.g_a
        for i in range(_CHUNK):
            g = a * g + W[i]
            out[i] = g
        self.g_state = g
        return out

    def _dist_chunk(self, k0: int, k1: int) -> np.ndarray:
        """(C, 6, B) disturbance for steps k0..k1-1, as Disturbance.table computes it."""
        C = k1 - k0
        D = np.empty((C, 6, self.B))
        A = self.sin_tab[self.d_pidx, k0:k1].T              # (C, B)
        Bs = self.sin_tab[self.d_aidx, k0:k1].T
        D[:, 0:3, :] = self.d_wind[None, :, :]
        D[:, 0:3, :] += A[:, None, :] * self.d_pamp[None, :, :]
        D[:, 3:6, :] = Bs[:, None, :] * self.d_aamp[None, :, :]
        if len(self.g_members):
            D[:, 0:3, self.g_members] += self._gust_chunk()[:C]
        D *= self.d_scale
        if not self.d_active.all():
            D[:, :, ~self.d_active] = 0.0
        return D

    # ---------------------------------------------------------------- laws
    def _position(self, xs: np.ndarray, ref, Wp: np.ndarray):
        """PositionTsmc.step for all members; xs in internal layout."""
        pd, vd, ad, yaw, yaw_rate = ref
        e = xs[0:3] - np.array(pd)[:, None]
        d = xs[6:9] - np.array(vd)[:, None]
        s = _surface(e, d, self.p_alpha, self.p_beta)
        if self.p_errors:
            z = np.concatenate([e, d])
        else:
            B = self.B
            z = np.concatenate([xs[0:3], xs[6:9], np.broadcast_to(np.array(pd + vd + ad)[:, None], (9, B))])
        phi = self.p_rbf.basis(z)
        y = _output(Wp, phi)
        nz = phi.any(axis=0)
        if not nz.all():
            y[:, ~nz] = 0.0
        w = _switch(self.p_kind, s, self.p_inv)
        u = y + self.p_c1 * s
        u += self.p_c2 * w
        u[2] -= self.p_g
        u *= self.p_negm
        ux, uy, uz = u[0], u[1], u[2]
        # limit_thrust_vector
        h2 = ux * ux + uy * uy
        vmax = self.p_tmax
        if self.p_use_margin.any():
            m = np.minimum(np.sqrt(h2), self.p_margin)
            vmax = np.where(self.p_use_margin, np.sqrt(np.maximum(self.p_tmax2 - m * m, 0.0)), vmax)
        low = uz < self.p_tmin
        high = ~low & (uz > vmax)
        sat = low | high
        uz = np.where(low, self.p_tmin, np.where(high, vmax, uz))
        t = uz * self.p_tan_tilt
        hmax2 = np.where(self.p_has_tilt, t * t, math.inf)
        rest = self.p_tmax2 - uz * uz
        hmax2 = np.where(self.p_tmax_fin & (rest < hmax2), np.where(rest > 0.0, rest, 0.0), hmax2)
        over = h2 > hmax2
        if over.any():
            f = np.sqrt(np.where(over, hmax2 / np.where(over, h2, 1.0), 1.0))
            ux = np.where(over, ux * f, ux)
            uy = np.where(over, uy * f, uy)
            sat = sat | over
        # thrust_vector_to_attitude
        ut = np.sqrt(ux * ux + uy * uy + uz * uz)
        cy, sy = math.cos(yaw), math.sin(yaw)
        pos_ut = ut > 0.0
        a = (ux * sy - uy * cy) / np.where(pos_ut, ut, 1.0)
        roll = _asin(np.clip(a, -1.0, 1.0))
        pitch = _atan2(ux * cy + uy * sy, uz)
        if not pos_ut.all():
            roll = np.where(pos_ut, roll, 0.0)
            pitch = np.where(pos_ut, pitch, 0.0)
            ut = np.where(pos_ut, ut, 0.0)
        upd = self.p_rbf.active & ~(sat & self.p_freeze)
        Wp = self.p_rbf.update(Wp, phi, s, upd) if upd.any() else Wp
        return roll, pitch, yaw, ut, yaw_rate, s, y, sat, Wp

    def _attitude(self, X: np.ndarray, cmd: np.ndarray, F: np.ndarray | None, Wa: np.ndarray):
        """AttitudeTsmc.step for all members; cmd rows (roll, pitch, yaw, thrust, yaw_rate)."""
        xi = X[3:6]
        xid = X[9:12]
        rd, pd, yd, yaw_rate = cmd[0], cmd[1], cmd[2], cmd[4]
        B = self.B
        if F is None:
            F = np.zeros((6, B))
            F[0], F[2], F[4] = rd, pd, yd
        m00, m01, m10, m11 = self.f_m
        yd_u = F[4] + ((yd - F[4] + _PI) % _TWO_PI - _PI)
        A0 = np.stack([F[0] - rd, F[2] - pd, F[4] - yd_u])
        B0 = np.stack([F[1], F[3], F[5] - yaw_rate])
        A1 = m00 * A0 + m01 * B0
        B1 = m10 * A0 + m11 * B0
        Fn = np.empty((6, B))
        Fn[0] = A1[0] + rd
        Fn[2] = A1[1] + pd
        Fn[4] = A1[2] + yd_u + yaw_rate * self.dt_att
        Fn[1] = B1[0]
        Fn[3] = B1[1]
        Fn[5] = B1[2] + yaw_rate
        fdd = self.f_negw2 * A1 - self.f_w_2 * B1
        e = np.stack([xi[0] - rd, xi[1] - pd, (xi[2] - yd + _PI) % _TWO_PI - _PI])
        d = xid - Fn[1::2]
        s = _surface(e, d, self.a_alpha, self.a_beta)
        if self.a_errors:
            z = np.concatenate([e, d])
        else:
            z = np.concatenate([xi, xid, np.stack([rd, pd, yd]), Fn[1::2], fdd])
        phi = self.a_rbf.basis(z)
        y = _output(Wa, phi)
        nz = phi.any(axis=0)
        if not nz.all():
            y[:, ~nz] = 0.0
        w = _switch(self.a_kind, s, self.a_inv)
        tq = y + self.a_c1 * s
        tq += self.a_c2 * w
        tq *= self.a_negJ
        tm = self.a_tm
        sat = ((tq > tm) | (tq < -tm)).any(axis=0)
        np.clip(tq, -tm, tm, out=tq)
        upd = self.a_rbf.active & ~(sat & self.a_freeze)
        Wa = self.a_rbf.update(Wa, phi, s, upd) if upd.any() else Wa
        return tq, Fn, s, y, sat, Wa

    def _mix(self, thrust: np.ndarray, tq: np.ndarray):
        """dynamics.mix for all members -> (U (5, B), rotor_sat (B,))."""
        kt, kt_l = self.kt, self.kt_l
        a = thrust / kt
        b = tq[0] / kt_l
        c = tq[1] / kt_l
        d = tq[2] / self.ktau
        w13 = 0.5 * (a + d)
        w24 = 0.5 * (a - d)
        Wr = np.stack([0.5 * (w13 + c), 0.5 * (w24 + b), 0.5 * (w13 - c), 0.5 * (w24 - b)])
        sat = ((Wr < self.lo) | (Wr > self.hi)).any(axis=0)
        w1, w2, w3, w4 = np.clip(Wr, self.lo, self.hi)
        U = np.empty((5, self.B))
        U[4] = w4 + w3 - w2 - w1
        if sat.any():
            U[0] = np.where(sat, kt * (w1 + w2 + w3 + w4), thrust)
            U[1] = np.where(sat, kt_l * (w2 - w4), tq[0])
            U[2] = np.where(sat, kt_l * (w1 - w3), tq[1])
            U[3] = np.where(sat, self.ktau * (w1 - w2 + w3 - w4), tq[2])
        else:
            U[0] = thrust
            U[1:4] = tq
        return U, sat

    # ---------------------------------------------------------------- plant
    def _alloc_plant(self) -> None:
        B = self.B
        self._Z = [np.empty((12, B)) for _ in range(4)]
        self._T6 = np.empty((6, B))
        self._ANG = np.empty((3, B))
        self._AB = np.empty((3, B))
        self._DR = np.empty((3, B))
        self._G2 = np.empty((2, B))
        self._CS = np.empty((3, B))
        self._SN = np.empty((3, B))
        self._TMP = np.empty(B)
        self._TMP3 = np.empty((3, B))
        self._S = np.empty((12, B))
        self._BB = np.empty((3, B))

    def _deriv(self, ang: np.ndarray, Z: np.ndarray, D: np.ndarray) -> None:
        """Z[6:12] = (acc, euler_ddot) of the stage whose (vel, rate) are in Z[0:6]."""
        mul, sub, add = np.multiply, np.subtract, np.add
        w = Z[3:6]
        AB, DR, G2, TMP = self._AB, self._DR, self._G2, self._TMP
        np.abs(w, out=AB)
        mul(self.KD, w, out=DR)
        DR *= AB                                       # k p |p|
        mul(w[2], self.A12, out=G2)                    # r a1, r a2
        G2 -= self._JRO
        G2 *= w[1::-1]                                 # q (r a1 - jro), p (r a2 - jro)
        WD = Z[9:12]
        sub(G2, DR[0:2], out=WD[0:2])
        mul(w[0], w[1], out=WD[2])
        WD[2] *= self.A3
        WD[2] -= DR[2]
        WD *= self.IJ
        WD += self._BB
        CS, SN = self._CS, self._SN
        if _cos is np.cos and _sin is np.sin:
            np.cos(ang, out=CS)
            np.sin(ang, out=SN)
        else:
            CS[:] = _cos(ang)
            SN[:] = _sin(ang)
        cph, cth, cps = CS
        sph, sth, sps = SN
        R = Z[6:9]
        mul(cph, cps, out=R[0])
        R[0] *= sth
        mul(sph, sps, out=TMP)
        R[0] += TMP
        mul(cph, sps, out=R[1])
        R[1] *= sth
        mul(sph, cps, out=TMP)
        R[1] -= TMP
        mul(cph, cth, out=R[2])
        R *= self._CT
        mul(self.NEGK, Z[0:3], out=self._TMP3)
        R += self._TMP3
        R[2] -= self.g
        R += D[0:3]

    def _rk4(self, X: np.ndarray, D: np.ndarray, h: float) -> None:
        """X <- X(t + h), in place (Rk4Plant.step, same operation order)."""
        h2 = 0.5 * h
        h6 = h / 6.0
        Z1, Z2, Z3, Z4 = self._Z
        T6, ANG = self._T6, self._ANG
        np.multiply(self._U[1:4], self.IJ, out=self._BB)
        self._BB += D[3:6]
        Z1[0:6] = X[6:12]
        self._deriv(X[3:6], Z1, D)
        for Zp, Zn, hh in ((Z1, Z2, h2), (Z2, Z3, h2), (Z3, Z4, h)):
            np.multiply(Zp[6:12], hh, out=T6)
            np.add(X[6:12], T6, out=Zn[0:6])
            np.multiply(Zp[3:6], hh, out=ANG)
            ANG += X[3:6]
            self._deriv(ANG, Zn, D)
        S = self._S
        np.add(Z2, Z3, out=S)
        S *= 2.0
        S += Z1
        S += Z4
        S *= h6
        X += S

    # ---------------------------------------------------------------- loop
    def run(self, record: str = "metrics", backend: str = "auto") -> list[BatchResult]:
        """Simulate; ``record`` is 'metrics' (streaming, any B) or 'trace' (full traces).

        ``backend``: 'numpy' (the vectorised loop below), 'jit' (plant_sitl.batch_jit, needs
        numba) or 'auto' (environment variable PLANT_SITL_BATCH_BACKEND, else jit when numba
        is installed). Both give the same bits.
        """
        if record not in ("metrics", "trace"):
            raise ValueError("record must be 'metrics' or 'trace'")
        if backend not in ("auto", "numpy", "jit"):
            raise ValueError("backend must be 'auto', 'numpy' or 'jit'")
        from . import batch_jit
        if backend == "auto":
            backend = os.environ.get("PLANT_SITL_BATCH_BACKEND", "auto")
            if backend not in ("auto", "numpy", "jit"):
                raise ValueError(f"PLANT_SITL_BATCH_BACKEND must be auto, numpy or jit (got {backend!r})")
        if backend == "jit" and not batch_jit.AVAILABLE:
            raise ValueError("backend 'jit' needs numba: pip install 'ann-tsmc-offboard[fast]'")
        self.backend = "jit" if backend == "jit" or (backend == "auto" and batch_jit.AVAILABLE) else "numpy"
        if self.backend == "jit":
            return self._run_jit(record)
        B, n, dt = self.B, self.n, self.dt
        traj = self.traj
        sink = _TraceSink(self) if record == "trace" else _MetricsSink(self)
        self._alloc_plant()
        X = self.X0.copy()
        XF = np.empty((12, B))
        k_end = np.full(B, n)
        sink.k_end = k_end
        alive = np.ones(B, dtype=bool)
        Wp = np.zeros((self.p_rbf.nodes, 3, B))
        Wa = np.zeros((self.a_rbf.nodes, 3, B))
        F = None
        y0 = traj(0.0).yaw_rad
        hover = np.stack([np.zeros(B), np.zeros(B), np.full(B, y0), self.hover_thrust, np.zeros(B)])
        cur = hover.copy()
        # link delay: ring of position commands; telemetry delay: ring of states
        max_link = int(self.n_link.max())
        R = max_link // self.pos_every + 2
        CB = np.empty((R, 5, B))
        link_uniform = bool(np.all(self.n_link == self.n_link[0]))
        max_tel = int(self.n_tel.max())
        L = max_tel + 1
        H = np.empty((L, 12, B)) if max_tel else None
        tel_uniform = bool(np.all(self.n_tel == self.n_tel[0]))
        ar = np.arange(B)
        self._U = np.empty((5, B))
        self._U[:] = 0.0
        self._JRO = np.zeros(B)
        self._CT = np.zeros(B)
        pos_every, att_every, chk_every = self.pos_every, self.att_every, self.check_every
        dt_att = self.dt_att
        err = np.seterr(all="ignore")
        t0 = time.perf_counter()
        try:
            for k0 in range(0, n, _CHUNK):
                k1 = min(n, k0 + _CHUNK)
                Dc = self._dist_chunk(k0, k1)
                sink.begin_chunk(k0, k1)
                SC = sink.states
                for k in range(k0, k1):
                    SC[k - k0] = X
                    if H is not None:
                        H[k % L] = X
                    if k % pos_every == 0:
                        if H is None:
                            xs = X
                        elif tel_uniform:
                            xs = H[max(k - max_tel, 0) % L]
                        else:
                            xs = H[np.maximum(k - self.n_tel, 0) % L, :, ar].T
                        ref = traj(k * dt)
                        roll, pitch, yaw, ut, yaw_rate, ps, pnn, psat, Wp = self._position(xs, ref, Wp)
                        i = k // pos_every
                        slot = CB[i % R]
                        slot[0] = roll
                        slot[1] = pitch
                        slot[2] = yaw
                        slot[3] = ut
                        slot[4] = yaw_rate
                        sink.pos(k, slot, ps, pnn, psat)
                    if k % att_every == 0:
                        if link_uniform:
                            j = k - max_link
                            cur = CB[(j // pos_every) % R] if j >= 0 else hover
                        else:
                            j = k - self.n_link
                            got = CB[(np.maximum(j, 0) // pos_every) % R, :, ar].T
                            cur = np.where(j >= 0, got, hover)
                        tq, F, as_, ann, asat_t, Wa = self._attitude(X, cur, F, Wa)
                        U, rsat = self._mix(cur[3], tq)
                        self._U = U
                        np.multiply(self.JR, U[4], out=self._JRO)
                        np.multiply(U[0], self.im, out=self._CT)
                        sink.att(k, cur, tq, rsat, as_, ann)
                    self._rk4(X, Dc[k - k0], dt)
                    if k % chk_every == 0:
                        sink.weights(k, _Rbf.norm(Wp), _Rbf.norm(Wa))
                        r = traj(k * dt + dt)[0]
                        ex = X[0] - r[0]
                        ey = X[1] - r[1]
                        ez = X[2] - r[2]
                        e2 = ex * ex + ey * ey + ez * ez
                        bad = ~(e2 <= 100.0) | ~(np.cos(X[3]) * np.cos(X[4]) >= 0.0) \
                            | ~np.isfinite(X).all(axis=0)
                        bad &= alive
                        if bad.any():
                            idx = np.flatnonzero(bad)
                            k_end[idx] = k + 1
                            XF[:, idx] = X[:, idx]
                            alive[idx] = False
                            # park the member (its trace has ended): a benign state, zero weights
                            X[:, idx] = self.X0[:, idx]
                            Wp[:, :, idx] = 0.0
                            Wa[:, :, idx] = 0.0
                sink.end_chunk(k0, k1, k_end)
        finally:
            np.seterr(**err)
        wall = time.perf_counter() - t0
        XF[:, alive] = X[:, alive]
        self.wall_s = wall
        return sink.finish(XF, k_end, ~alive, wall)


    def _run_jit(self, record: str) -> list[BatchResult]:
        from .batch_jit import chunk_kernel, pack, _KIND
        B, n, dt = self.B, self.n, self.dt
        traj = self.traj
        sink = _TraceSink(self) if record == "trace" else _MetricsSink(self)
        PM, PV = pack(self)
        X = self.X0.copy()
        XF = np.empty((12, B))
        k_end = np.full(B, n, dtype=np.int64)
        sink.k_end = k_end
        alive = np.ones(B, dtype=np.bool_)
        Wp = np.zeros((self.p_rbf.nodes, 3, B))
        Wa = np.zeros((self.a_rbf.nodes, 3, B))
        F = np.zeros((6, B))
        U = np.zeros((5, B))
        R = int(self.n_link.max()) // self.pos_every + 2
        CB = np.zeros((R, 5, B))
        L = int(self.n_tel.max()) + 1
        H = np.zeros((L, 12, B))
        pe, ae, ce = self.pos_every, self.att_every, self.check_every
        # wall_s counts the trajectory tables: sim.run samples the trajectory inside its loop
        t0 = time.perf_counter()
        # trajectory tables: position-loop samples traj(k dt), check samples traj(k dt + dt)
        tab = sample_table(traj, np.arange(n // pe + 2) * pe * dt)
        REFP = np.column_stack([tab, np.cos(tab[:, 9]), np.sin(tab[:, 9])])
        REFC = np.ascontiguousarray(sample_table(traj, np.arange(n // ce + 2) * ce * dt + dt)[:, 0:3])
        pr, ar_ = self.p_rbf, self.a_rbf
        p_isc = np.ascontiguousarray(pr.inv_scale)
        a_isc = np.ascontiguousarray(ar_.inv_scale)
        DM = np.zeros((14, B))
        DM[0] = self.d_active
        DM[1] = self.d_scale
        DM[2:5] = self.d_wind
        DM[5:8] = self.d_pamp
        DM[8:11] = self.d_aamp
        DM[11] = self.d_pidx
        DM[12] = self.d_aidx
        DM[13] = -1.0
        DM[13, self.g_members] = np.arange(len(self.g_members))
        SINT = np.ascontiguousarray(self.sin_tab)
        stream = record == "metrics"
        MA = np.zeros((27, B))
        MA[4] = MA[7] = MA[25] = MA[26] = -np.inf
        MA[5] = MA[6] = -1.0
        REFALL = sink.ref if stream else np.zeros((1, 3))
        for k0 in range(0, n, _CHUNK):
            k1 = min(n, k0 + _CHUNK)
            if len(self.g_members):
                GST = np.ascontiguousarray(self._gust_chunk()[:k1 - k0].transpose(2, 0, 1))
            else:
                GST = np.zeros((1, 1, 3))
            sink.begin_chunk(k0, k1)
            SC = sink.states
            kp0 = -(-k0 // pe) * pe
            ka0 = -(-k0 // ae) * ae
            kc0 = -(-k0 // ce) * ce
            PK = np.arange(kp0, k1, pe)
            AK = np.arange(ka0, k1, ae)
            WK = np.arange(kc0, k1, ce)
            # member-major buffers for the kernel (each member's chunk is contiguous)
            C = k1 - k0
            if stream:       # the kernel accumulates the metrics itself: no record buffers
                SCm = np.empty((B, 1, 12))
                PRm = np.empty((B, 1, 11))
                ARm = np.empty((B, 1, 14))
                WRm = np.empty((B, 1, 2))
            else:
                SCm = np.empty((B, C, 12))
                PRm = np.empty((B, len(PK), 11))
                ARm = np.empty((B, len(AK), 14))
                WRm = np.empty((B, len(WK), 2))
            chunk_kernel(k0, k1, dt, self.dt_pos, self.dt_att, pe, ae, ce,
                         _KIND[self.p_kind], _KIND[self.a_kind], self.p_errors, self.a_errors,
                         pr.unit, ar_.unit, PM, PV, p_isc, np.ascontiguousarray(pr.lin),
                         np.ascontiguousarray(pr.const), a_isc, np.ascontiguousarray(ar_.lin),
                         np.ascontiguousarray(ar_.const), X, self.X0, Wp, Wa, F, U, CB, H, alive,
                         k_end, XF, REFP, REFC, SINT, DM, GST, SCm, PRm, ARm, WRm, kp0, ka0, kc0,
                         stream, MA, REFALL, float(self.window_start_s))
            if stream:
                continue
            SC[:C] = SCm.transpose(1, 2, 0)
            sink.blocks(PK, np.ascontiguousarray(PRm.transpose(1, 2, 0)), AK,
                        np.ascontiguousarray(ARm.transpose(1, 2, 0)), WK,
                        np.ascontiguousarray(WRm.transpose(1, 2, 0)))
            sink.end_chunk(k0, k1, k_end)
        wall = time.perf_counter() - t0
        XF[:, alive] = X[:, alive]
        self.wall_s = wall
        if stream:
            sink.sq = MA[0:3].copy()
            sink.cnt = MA[3].copy()
            sink.emax = MA[4].copy()
            sink.last5 = MA[5].astype(int)
            sink.last10 = MA[6].astype(int)
            sink.tilt = MA[7].copy()
            sink.finite = MA[8] == 0.0
            sink.att_sq = MA[9:11].copy()
            sink.att_cnt = MA[11].copy()
            sink.tv = MA[12:15].copy()
            sink.thr_tv = MA[15].copy()
            has = MA[20] != 0.0
            sink.t_first = np.where(has, MA[21], np.nan)
            sink.t_last = np.where(has, MA[22], np.nan)
            sink.n_ctrl = MA[23].copy()
            sink.sat_cnt = MA[24].copy()
            sink.nn_pos = MA[25].copy()
            sink.nn_att = MA[26].copy()
        return sink.finish(XF, k_end, ~alive, wall)


# -------------------------------------------------------------------- sinks

class _TraceSink:
    """Keeps everything; builds sim.py's trace dicts and metrics (small batches, tests)."""

    def __init__(self, bs: BatchSim):
        self.bs = bs
        B = bs.B
        self.states = np.empty((_CHUNK, 12, B))
        self._st, self._pk, self._pr, self._ak, self._ar, self._wk, self._wr = [], [], [], [], [], [], []

    def begin_chunk(self, k0, k1):
        pass

    def pos(self, k, cmd, s, nn, sat):
        self._pk.append(k)
        self._pr.append(np.concatenate([cmd[0:4], s, nn, sat[None].astype(float)]))

    def att(self, k, cmd, tq, rsat, s, nn):
        self._ak.append(k)
        self._ar.append(np.concatenate([cmd[0:4], tq, rsat[None].astype(float), s, nn]))

    def weights(self, k, pn, an):
        self._wk.append(k)
        self._wr.append(np.stack([pn, an]))

    def blocks(self, PK, PR, AK, AR, WK, WR):
        self._pk.extend(PK.tolist())
        self._pr.extend(PR)
        self._ak.extend(AK.tolist())
        self._ar.extend(AR)
        self._wk.extend(WK.tolist())
        self._wr.extend(WR)

    def end_chunk(self, k0, k1, k_end):
        self._st.append(self.states[:k1 - k0].copy())

    def finish(self, XF, k_end, diverged, wall):
        from .sim import _metrics
        bs = self.bs
        dt = bs.dt
        st_all = np.concatenate(self._st)                      # (n, 12, B)
        pk, ak, wk = np.array(self._pk), np.array(self._ak), np.array(self._wk)
        pr, arr, wr = np.array(self._pr), np.array(self._ar), np.array(self._wr)
        out = []
        for b, cfg in enumerate(bs.cfgs):
            ke = int(k_end[b])
            states = np.concatenate([st_all[:ke, :, b], XF[None, :, b]])[:, _TO_SIM]
            t = np.arange(len(states)) * dt
            traj = bs.traj
            ref = sample_table(traj, t)[:, 0:3]
            tr: dict[str, np.ndarray] = {"t": t, "state": states, "pos_ref": ref}
            pm = pk < ke
            if pm.any():
                p = pr[pm, :, b]
                tr["pos_t"] = pk[pm] * dt
                tr["pos_cmd"] = p[:, 0:4].copy()
                tr["pos_s"] = p[:, 4:7].copy()
                tr["pos_nn"] = p[:, 7:10].copy()
                tr["pos_sat"] = p[:, 10] != 0.0
            am = ak < ke
            if am.any():
                a = arr[am, :, b]
                tr["att_t"] = ak[am] * dt
                tr["att_ref"] = a[:, 0:3].copy()
                tr["thrust_cmd"] = a[:, 3].copy()
                tr["torque_cmd"] = a[:, 4:7].copy()
                tr["rotor_sat"] = a[:, 7] != 0.0
                tr["att_s"] = a[:, 8:11].copy()
                tr["att_nn"] = a[:, 11:14].copy()
                tr["att_state_idx"] = ak[am]
            wm = wk < ke
            if wm.any():
                tr["w_t"] = wk[wm] * dt
                tr["pos_w_norm"] = wr[wm, 0, b].copy()
                tr["att_w_norm"] = wr[wm, 1, b].copy()
            div = bool(diverged[b])
            if states.size and not np.all(np.isfinite(states)):
                div = True
            m = _metrics(tr, cfg, div, wall / bs.B, ke * dt)
            out.append(BatchResult(bs.controller, m, tr))
        return out


class _MetricsSink:
    """Streaming metrics (tracking_metrics' definitions) without keeping the traces."""

    def __init__(self, bs: BatchSim):
        self.bs = bs
        B = bs.B
        n = bs.n
        self.states = np.empty((_CHUNK, 12, B))
        t_all = np.arange(n + 1) * bs.dt
        self.t_all = t_all
        traj = bs.traj
        self.ref = np.ascontiguousarray(sample_table(traj, t_all)[:, 0:3])   # (n+1, 3)
        self.start = bs.window_start_s
        z = np.zeros
        self.sq = z((3, B))
        self.cnt = z(B)
        self.emax = np.full(B, -np.inf)
        self.last5 = np.full(B, -1)
        self.last10 = np.full(B, -1)
        self.tilt = np.full(B, -np.inf)
        self.finite = np.ones(B, dtype=bool)
        self.att_sq = z((2, B))
        self.att_cnt = z(B)
        self.tv = z((3, B))
        self.thr_tv = z(B)
        self.prev_tq = None
        self.prev_thr = None
        self.t_first = np.full(B, np.nan)
        self.t_last = np.full(B, np.nan)
        self.n_ctrl = z(B)
        self.sat_cnt = z(B)
        self.nn_pos = np.full(B, -np.inf)
        self.nn_att = np.full(B, -np.inf)
        self._att_buf = []
        self._att_block = None

    def begin_chunk(self, k0, k1):
        self._att_buf = []

    def pos(self, k, cmd, s, nn, sat):
        v = np.sqrt((nn * nn).sum(axis=0))
        np.maximum(self.nn_pos, np.where(k < self.k_end, v, -np.inf), out=self.nn_pos)

    def att(self, k, cmd, tq, rsat, s, nn):
        self._att_buf.append((k, cmd[0:2].copy(), cmd[3].copy(), tq.copy(), rsat, np.sqrt((nn * nn).sum(axis=0))))

    def weights(self, k, pn, an):
        pass

    def blocks(self, PK, PR, AK, AR, WK, WR):
        if len(PK):
            nn = PR[:, 7:10, :]
            v = np.sqrt((nn * nn).sum(axis=1))
            v = np.where(PK[:, None] < self.k_end[None, :], v, -np.inf)
            np.maximum(self.nn_pos, v.max(axis=0), out=self.nn_pos)
        if len(AK):
            nn = AR[:, 11:14, :]
            self._att_block = (AK, AR[:, 0:2, :], AR[:, 3, :], AR[:, 4:7, :], AR[:, 7, :] != 0.0,
                               np.sqrt((nn * nn).sum(axis=1)))

    def end_chunk(self, k0, k1, k_end):
        bs = self.bs
        dt = bs.dt
        C = k1 - k0
        S = self.states[:C]
        ks = np.arange(k0, k1)
        valid = ks[:, None] < k_end[None, :]                 # (C, B): states before k_end
        self._accumulate_states(S, ks, valid)
        self._accumulate_att(k_end)

    def _accumulate_states(self, S, ks, valid):
        t = self.t_all[ks]
        ref = self.ref[ks]                                   # (C, 3)
        err = S[:, 0:3, :] - ref[:, :, None]                 # (C, 3, B)
        e2 = (err * err).sum(axis=1)                         # (C, B)
        err3 = np.sqrt(e2)
        win = (t >= self.start)[:, None] & valid
        self.sq += np.where(win[:, None, :], err * err, 0.0).sum(axis=0)
        self.cnt += win.sum(axis=0)
        self.emax = np.maximum(self.emax, np.where(win, err3, -np.inf).max(axis=0))
        for band, attr in ((0.05, "last5"), (0.10, "last10")):
            out = ~(err3 <= band) & valid
            anyo = out.any(axis=0)
            if anyo.any():
                last = len(ks) - 1 - np.argmax(out[::-1], axis=0)
                cur = getattr(self, attr)
                setattr(self, attr, np.where(anyo, ks[last], cur))
        c = np.cos(S[:, 3, :]) * np.cos(S[:, 4, :])
        tilt = np.arccos(np.clip(c, -1.0, 1.0))
        self.tilt = np.maximum(self.tilt, np.where(valid, tilt, -np.inf).max(axis=0))
        fin = np.isfinite(S).all(axis=1) | ~valid
        self.finite &= fin.all(axis=0)

    def _accumulate_att(self, k_end):
        bs = self.bs
        dt = bs.dt
        if self._att_block is not None:
            ks, ref, thr, tq, rsat, nn = self._att_block
            self._att_block = None
        elif self._att_buf:
            ks = np.array([r[0] for r in self._att_buf])
            ref = np.array([r[1] for r in self._att_buf])        # (A, 2, B)
            thr = np.array([r[2] for r in self._att_buf])        # (A, B)
            tq = np.array([r[3] for r in self._att_buf])         # (A, 3, B)
            rsat = np.array([r[4] for r in self._att_buf])       # (A, B)
            nn = np.array([r[5] for r in self._att_buf])         # (A, B)
        else:
            return
        valid = ks[:, None] < k_end[None, :]
        self.nn_att = np.maximum(self.nn_att, np.where(valid, nn, -np.inf).max(axis=0))
        # attitude is sampled at the state of the same step k (before the plant step)
        k0 = self._chunk_k0(ks)
        att = self.states[ks - k0][:, 3:5, :]
        t = ks * dt
        win = (t >= self.start)[:, None] & valid
        ea = att - ref
        self.att_sq += np.where(win[:, None, :], ea * ea, 0.0).sum(axis=0)
        self.att_cnt += win.sum(axis=0)
        self.sat_cnt += (rsat & win).sum(axis=0)
        self.n_ctrl += win.sum(axis=0)
        # total variation over consecutive window samples (the window rows of a member are
        # contiguous: t >= start and k < k_end)
        anyw = win.any(axis=0)
        if not anyw.any():
            return
        B = bs.B
        if self.prev_tq is None:
            self.prev_tq = np.full((3, B), np.nan)
            self.prev_thr = np.full(B, np.nan)
        pair = win[1:] & win[:-1]
        self.tv += np.where(pair[:, None, :], np.abs(np.diff(tq, axis=0)), 0.0).sum(axis=0)
        self.thr_tv += np.where(pair, np.abs(np.diff(thr, axis=0)), 0.0).sum(axis=0)
        has = win[0] & ~np.isnan(self.prev_thr)
        self.tv += np.where(has, np.abs(tq[0] - np.where(has, self.prev_tq, 0.0)), 0.0)
        self.thr_tv += np.where(has, np.abs(thr[0] - np.where(has, self.prev_thr, 0.0)), 0.0)
        first = np.argmax(win, axis=0)
        last = len(ks) - 1 - np.argmax(win[::-1], axis=0)
        ar = np.arange(B)
        self.prev_tq = np.where(anyw, tq[last, :, ar].T, self.prev_tq)
        self.prev_thr = np.where(anyw, thr[last, ar], self.prev_thr)
        self.t_first = np.where(anyw & np.isnan(self.t_first), t[first], self.t_first)
        self.t_last = np.where(anyw, t[last], self.t_last)

    def _chunk_k0(self, ks):
        return (ks[0] // _CHUNK) * _CHUNK

    def finish(self, XF, k_end, diverged, wall):
        bs = self.bs
        dt = bs.dt
        B = bs.B
        # the final state x_{k_end} of every member
        ref_end = self.ref[k_end]                            # (B, 3)
        err = XF[0:3] - ref_end.T
        e2 = (err * err).sum(axis=0)
        err3 = np.sqrt(e2)
        t_end = k_end * dt
        win = t_end >= self.start
        self.sq += np.where(win, err * err, 0.0)
        self.cnt += win
        self.emax = np.where(win, np.maximum(self.emax, err3), self.emax)
        for band, attr in ((0.05, "last5"), (0.10, "last10")):
            cur = getattr(self, attr)
            setattr(self, attr, np.where(~(err3 <= band), k_end, cur))
        c = np.cos(XF[3]) * np.cos(XF[4])
        self.tilt = np.maximum(self.tilt, np.arccos(np.clip(c, -1.0, 1.0)))
        self.finite &= np.isfinite(XF).all(axis=0)
        out = []
        for b, cfg in enumerate(bs.cfgs):
            N = int(k_end[b]) + 1
            m: dict[str, Any] = {}
            if self.cnt[b] > 0:
                m["pos_rms_3d_m"] = _f(math.sqrt(self.sq[:, b].sum() / self.cnt[b]))
                m["pos_max_3d_m"] = _f(self.emax[b])
                m["pos_rms_xyz_m"] = _list(np.sqrt(self.sq[:, b] / self.cnt[b]))
            else:
                m["pos_rms_3d_m"] = m["pos_max_3d_m"] = m["pos_rms_xyz_m"] = None
            for key, attr in (("settle_5cm_s", "last5"), ("settle_10cm_s", "last10")):
                last = int(getattr(self, attr)[b])
                m[key] = 0.0 if last < 0 else (None if last >= N - 1 else float((last + 1) * dt))
            m["att_rms_rad"] = (_list(np.sqrt(self.att_sq[:, b] / self.att_cnt[b]))
                                if self.att_cnt[b] > 0 else None)
            m["tilt_max_rad"] = _f(self.tilt[b])
            if self.n_ctrl[b] > 1:
                span = float(self.t_last[b] - self.t_first[b])
                m["torque_tv_nm_s"] = _list(self.tv[:, b] / span)
                m["thrust_tv_n_s"] = _f(self.thr_tv[b] / span)
            else:
                m["torque_tv_nm_s"] = m["thrust_tv_n_s"] = None
            m["saturation_frac"] = _f(self.sat_cnt[b] / self.n_ctrl[b]) if self.n_ctrl[b] > 0 else None
            m["nn_out_max"] = {"position": _f(self.nn_pos[b]) if np.isfinite(self.nn_pos[b]) else None,
                               "attitude": _f(self.nn_att[b]) if np.isfinite(self.nn_att[b]) else None}
            m["diverged"] = bool(diverged[b] or not self.finite[b])
            m["sim_s"] = _f(k_end[b] * dt)
            m["wall_s"] = _f(wall / B)
            m["window_start_s"] = bs.window_start_s
            m["unavailable"] = sorted(k for k in METRIC_KEYS if m.get(k) is None
                                      and k not in ("settle_5cm_s", "settle_10cm_s"))
            out.append(BatchResult(bs.controller, m, None))
        return out


# -------------------------------------------------------------------- entry points

def run_batch(cfgs: Sequence, controller: str = "ann-tsmc", record: str = "metrics",
              backend: str = "auto") -> list[BatchResult]:
    """Simulate the structurally identical ``cfgs`` as one batch (one process)."""
    return BatchSim(cfgs, controller).run(record, backend)


def _run_part(args):
    cfgs, controller = args
    res = BatchSim(cfgs, controller, checked=True).run("metrics")
    return [r.metrics for r in res]


def split(items: Sequence, parts: int) -> list[list]:
    parts = max(1, min(parts, len(items)))
    q, r = divmod(len(items), parts)
    out, i = [], 0
    for p in range(parts):
        j = i + q + (1 if p < r else 0)
        out.append(list(items[i:j]))
        i = j
    return out


def run_many(cfgs: Sequence, controller: str = "ann-tsmc", workers: int | None = None,
             client=None, max_batch: int = 256) -> list[dict]:
    """Metrics of every configuration, batched by structure and spread over processes.

    ``workers``: local processes (default: all cores, 1 = in this process); ``client``: a
    ``dask.distributed.Client`` to run the parts on instead.
    """
    import os
    cfgs = list(cfgs)
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cfgs):
        groups.setdefault(structure_key(c), []).append(i)
    if client is None:
        workers = workers or os.cpu_count() or 1
    nparts = workers if client is None else max(1, len(client.scheduler_info().get("workers", {})) or 1)
    tasks: list[tuple[list[int], list]] = []
    for idx in groups.values():
        nchunks = max(nparts, -(-len(idx) // max_batch))
        for part in split(idx, nchunks):
            if part:
                tasks.append((part, [cfgs[i] for i in part]))
    results: list[dict | None] = [None] * len(cfgs)
    payload = [(c, controller) for _, c in tasks]
    if client is not None:
        futs = client.map(_run_part, payload, pure=False)
        outs = client.gather(futs)
    elif workers == 1 or len(tasks) == 1:
        outs = [_run_part(p) for p in payload]
    else:
        import multiprocessing as mp
        ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
        with ctx.Pool(min(workers, len(tasks))) as pool:
            outs = pool.map(_run_part, payload)
    for (idx, _), ms in zip(tasks, outs):
        for i, m in zip(idx, ms):
            results[i] = m
    return results  # type: ignore[return-value]
