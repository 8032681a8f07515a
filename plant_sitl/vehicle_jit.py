"""The SITL's vehicle stepped by a compiled kernel (numba; ``sitl.physics_backend``).

:class:`JitVehicleSim` is a :class:`plant_sitl.vehicle.VehicleSim` whose plant steps run in
:func:`vehicle_kernel`, n steps per call, bit-identical to ``VehicleSim.step`` (the tests
step both side by side). The kernel calls the compiled attitude law, mixer and RK4 step of
:mod:`offline_sim.kernel` (``att_law``, ``mix_rotors``, ``rk4``: one compiled copy of those
expressions, shared with the batched simulator) and adds what ``VehicleSim.step`` does around
them: the attitude-loop divider, ground contact, the disturbance table, acc_enu, the torque,
input and rotor-saturation records, and :class:`FlightStats`.

What stays Python: the PX4 cascade of the autopilot's own modes (run every ``pos_every``
steps, between two kernel calls, exactly where ``step`` runs it), gust disturbances (a
vehicle with gusts steps in Python), and everything the autopilot and the wire see (they read
the same attributes as before, written back after every call). The attitude law's state
(weights, command filter) lives in arrays while compiled; reading ``astate`` converts it back
exactly (floats to floats), assigning it (``motors_off``) converts it in.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.control import AttitudeTsmc
from offboard.control.attitude import AttitudeLawState

from . import batch_jit as _bj
from .vehicle import ATTITUDE, OFF, POSITION, FlightStats, VehicleSim

AVAILABLE = _bj.AVAILABLE
_SOURCE = {OFF: 0, ATTITUDE: 1, POSITION: 2}
_KIND = _bj._KIND
# float state S: x (12, ENU), u (5), torque (3), acc_enu (3), att_cmd (5), stats (7)
_NS = 35
# int state I: k, on_ground, rotor_sat, source, att_cnt, att_steps, rotor_sat_steps, primed,
# -, disturbance table's first step, att_every, disturbance active, switch kind, errors
# input, unit scale
_NI = 16
# float constants K: dt, dt_att, 1/dt, 2.0


def backend_for(choice: str) -> str:
    """'jit' or 'python' for a ``sitl.physics_backend`` value (auto: jit when numba is there)."""
    if choice not in ("auto", "python", "jit"):
        raise ValueError(f"physics_backend must be auto, python or jit (got {choice!r})")
    if choice == "jit" and not AVAILABLE:
        raise ValueError("sitl.physics_backend=jit needs numba: pip install 'ann-tsmc-offboard[fast]'")
    if choice == "auto":
        return "jit" if AVAILABLE else "python"
    return choice


def make_vehicle(cfg, initial_yaw_enu_rad: float = 0.0, controller: str = "ann-tsmc",
                 backend: str | None = None) -> VehicleSim:
    """The vehicle for ``backend`` (default: ``cfg.sitl.physics_backend``). 'auto' falls back
    to Python for what the kernel does not implement (a controller other than ann-tsmc)."""
    choice = cfg.sitl.physics_backend if backend is None else backend
    be = backend_for(choice)
    if be == "jit" and controller != "ann-tsmc":
        if choice == "jit":
            raise ValueError(f"the compiled vehicle implements ann-tsmc only (got {controller!r})")
        be = "python"
    if be == "jit":
        return JitVehicleSim(cfg, initial_yaw_enu_rad, controller)
    return VehicleSim(cfg, initial_yaw_enu_rad, controller)


def pack_law(law: AttitudeTsmc, attitude_cfg, P, plant_c, dt_att: float):
    """PM, PV and the RBF tables of :mod:`offline_sim.kernel` for one vehicle (B = 1), the
    constants taken from the law and plant objects as ``batch.BatchSim`` takes them."""
    from .batch import _Rbf
    PMI, PVI = _bj.PMI, _bj.PVI
    PM = np.zeros((len(_bj.PM_ROWS), 1))
    PV = np.zeros((len(_bj.PV_ROWS), 3, 1))
    (im, g, kx, ky, kz, ijx, ijy, ijz, a1, a2, a3, jr, kp, kq, kr) = plant_c
    r = _Rbf([law.rbf], dt_att)
    fm = law.filter._matrix(dt_att)
    vals = {"im": im, "g": g, "a1": a1, "a2": a2, "a3": a3, "jr": jr,
            "kt": P.thrust_coeff, "kt_l": P.thrust_coeff * P.arm_length_m, "ktau": P.torque_coeff,
            "lo": P.rotor_thrust_min_n / P.thrust_coeff, "hi": P.rotor_thrust_max_n / P.thrust_coeff,
            "a_inv": 1.0 / attitude_cfg.eps, "a_freeze": float(law.freeze_when_saturated),
            "m00": fm[0], "m01": fm[1], "m10": fm[2], "m11": fm[3],
            "negw2": -law._w2[0], "w_2": law._w2[1],
            "a_negk2": r.neg_k2[0], "a_gs": r.g[0], "a_gdt": r.gdt[0], "a_leak": r.leak[0],
            "a_emod": r.emod[0], "a_active": float(r.active[0]), "a_bound": r.bound[0]}
    for name, v in vals.items():
        PM[PMI[name], 0] = v
    tm = law.torque_max if law.torque_max is not None else (math.inf,) * 3
    vv = {"negk": (-kx, -ky, -kz), "ij": (ijx, ijy, ijz), "kd": (kp, kq, kr),
          "a_alpha": law.alpha, "a_beta": law.beta, "a_c1": law.c1, "a_c2": law.c2, "a_tm": tm,
          "a_negJ": tuple(-j for j in law.J)}
    for name, v in vv.items():
        PV[PVI[name], :, 0] = v
    tabs = (np.ascontiguousarray(r.inv_scale), np.ascontiguousarray(r.lin),
            np.ascontiguousarray(r.const))
    return PM, PV, tabs, _KIND[attitude_cfg.switching], law.errors_input, r.unit


def _tuple_attr(lo: int, hi: int, slot: str):
    """A VehicleSim tuple attribute stored in S[lo:hi] (read back as a tuple of Python
    floats, cached until the next kernel call)."""
    def get(self):
        c = getattr(self, slot)
        if c is None:
            c = tuple(self._S[lo:hi].tolist())
            setattr(self, slot, c)
        return c

    def put(self, value):
        self._S[lo:hi] = value
        setattr(self, slot, tuple(value))
    return property(get, put)


def _float_attr(i: int):
    return property(lambda self: float(self._S[i]), lambda self, v: self._S.__setitem__(i, v))


def _int_attr(i: int, kind=int):
    return property(lambda self: kind(self._I[i]), lambda self, v: self._I.__setitem__(i, v))


class _KernelStats(FlightStats):
    """FlightStats whose figures live in the compiled vehicle's arrays."""

    def __init__(self, S, I):                   # noqa: the dataclass fields are properties
        self._S = S
        self._I = I
        self.extra = {}

    tilt_max_rad = _float_attr(28)
    torque_tv_nm = _float_attr(29)
    att_err_sq_sum = _float_attr(30)
    att_err_max_rad = _float_attr(31)
    max_altitude_m = _float_attr(32)
    airborne_s = _float_attr(33)
    att_steps = _int_attr(5)
    rotor_sat_steps = _int_attr(6)


class JitVehicleSim(VehicleSim):
    """VehicleSim with compiled plant steps; ``advance(n)`` == n calls of ``VehicleSim.step``.

    The vehicle's state (x, u, torque, acc_enu, k, on_ground, rotor_sat, the attitude-loop
    divider and the flight statistics) is stored in the kernel's arrays; the attributes of
    VehicleSim read and write them, so every VehicleSim method (and the gust path, which
    steps in Python) works on the same storage."""

    backend = "jit"

    x = _tuple_attr(0, 12, "_cx")
    u = _tuple_attr(12, 17, "_cu")
    torque = _tuple_attr(17, 20, "_ctq")
    acc_enu = _tuple_attr(20, 23, "_cacc")
    _cos_tilt_min = _float_attr(34)
    k = _int_attr(0)
    on_ground = _int_attr(1, bool)
    rotor_sat = _int_attr(2, bool)
    _att_cnt = _int_attr(4)
    _dk0 = _int_attr(9)

    def __init__(self, cfg, initial_yaw_enu_rad: float = 0.0, controller: str = "ann-tsmc"):
        if not AVAILABLE:
            raise ValueError("the compiled vehicle needs numba: pip install 'ann-tsmc-offboard[fast]'")
        if controller != "ann-tsmc":
            raise ValueError(f"the compiled vehicle implements ann-tsmc only (got {controller!r})")
        self._law_in_arrays = False
        self._S = np.zeros(_NS)
        self._I = np.zeros(_NI, dtype=np.int64)
        self._K = np.zeros(8)
        self._cx = self._cu = self._ctq = self._cacc = None
        self._cmd_packed = None
        super().__init__(cfg, initial_yaw_enu_rad, controller)
        self.stats = _KernelStats(self._S, self._I)
        nodes = self.att_law.rbf.nodes
        self._Wa = np.zeros((nodes, 3, 1))
        self._F = np.zeros((6, 1))
        self._dtab = np.zeros((0, 6))
        self._gusts = self.dist.gusts is not None
        K = self._K
        K[0] = self.dt
        K[1] = self.dt_att
        K[2] = self._inv_dt
        K[3] = 2.0                                   # an exponent the compiler cannot see
        I = self._I
        I[10] = self.att_every
        I[11] = 1 if self.dist._active else 0
        self._pack(cfg.attitude_controller)
        self._kernel_call(0)                         # compile / load the kernel now

    # ------------------------------------------------------------------ law constants + state
    def _pack(self, attitude_cfg) -> None:
        from .dynamics import Rk4Plant
        (self._PM, self._PV, (self._isc, self._lin, self._const), kind, errors,
         unit) = pack_law(self.att_law, attitude_cfg, self.P, Rk4Plant(self.P, self.dt)._c,
                          self.dt_att)
        self._I[12] = kind
        self._I[13] = 1 if errors else 0
        self._I[14] = 1 if unit else 0

    def set_attitude_gains(self, attitude_cfg) -> None:
        state = self.astate                      # the law's state is kept (exact copy)
        super().set_attitude_gains(attitude_cfg)
        self._pack(attitude_cfg)
        self.astate = state

    @property
    def astate(self) -> AttitudeLawState:
        if self._law_in_arrays:
            W = self._Wa
            w = (tuple(W[:, 0, 0].tolist()), tuple(W[:, 1, 0].tolist()), tuple(W[:, 2, 0].tolist()))
            self._astate = AttitudeLawState(w, tuple(self._F[:, 0].tolist()), bool(self._I[7]))
            self._law_in_arrays = False
        return self._astate

    @astate.setter
    def astate(self, state: AttitudeLawState) -> None:
        self._astate = state
        self._law_in_arrays = False

    def _law_to_arrays(self) -> None:
        s = self._astate
        W = self._Wa
        for j in range(3):
            W[:, j, 0] = s.weights[j]
        self._F[:, 0] = s.filt
        self._I[7] = 1 if s.primed else 0
        self._law_in_arrays = True

    def _new_table(self, d: np.ndarray):
        """The table kept as the array the kernel reads (its first step is ``_dk0``, I[9])."""
        return np.ascontiguousarray(d)

    def _table_row(self, i: int) -> tuple:
        return tuple(self._dtab[i].tolist())

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        self.advance(1)

    def advance(self, n: int) -> None:
        """n plant steps, exactly as n calls of ``VehicleSim.step``."""
        if self._gusts:
            self.astate                          # the law state back in Python
            for _ in range(n):
                VehicleSim.step(self)
            return
        while n > 0:
            if self.source == POSITION and self.pos_ref is not None:
                if self._pos_cnt == 0:          # the position law's step (VehicleSim.step)
                    self._pos_cnt = self.pos_every
                    x = self.x
                    cmd, self.pstate, _ = self.pos_law.step(
                        self.pstate, (x[0:3], x[3:6], x[8]), self.pos_ref, self.dt_pos)
                    self.att_cmd = cmd
                m = n if n < self._pos_cnt else self._pos_cnt
                self._kernel_call(m)
                self._pos_cnt -= m
            else:
                m = n
                self._kernel_call(m)
            n -= m

    def _kernel_call(self, n: int) -> None:
        if not self._law_in_arrays:
            self._law_to_arrays()
        c = self.att_cmd
        if c is not self._cmd_packed:
            self._S[23:28] = c
            self._cmd_packed = c
        I = self._I
        I[3] = _SOURCE[self.source]
        S = self._S
        done = vehicle_kernel(n, S, I, self._K, self._Wa, self._F, self._PM, self._PV, self._isc,
                              self._lin, self._const, self._dtab)
        while done < n:                          # the disturbance table ends: the next chunk
            self._disturbance(int(I[0]))
            done += vehicle_kernel(n - done, S, I, self._K, self._Wa, self._F, self._PM,
                                   self._PV, self._isc, self._lin, self._const, self._dtab)
        self._cx = self._cu = self._ctq = self._cacc = None


if AVAILABLE:
    from numba import njit

    att_law, mix_rotors, rk4 = _bj.att_law, _bj.mix_rotors, _bj.rk4

    @njit(**_bj._opts)
    def vehicle_kernel(n, S, I, K, Wa, F, PM, PV, a_isc, a_lin, a_const, D):
        """Up to n steps of VehicleSim.step; returns the steps done (fewer when the
        disturbance table D, rows k - dk0, ends: the caller extends it and calls again)."""
        PI = math.pi
        TWO_PI = 2.0 * math.pi
        kt = PM[6, 0]; kt_l = PM[7, 0]; ktau = PM[8, 0]; lo = PM[9, 0]; hi = PM[10, 0]
        dt = K[0]; dt_att = K[1]; inv_dt = K[2]; tw = K[3]
        dk0 = I[9]; att_every = I[10]; d_active = I[11] != 0
        a_kind = I[12]; a_errors = I[13] != 0; a_unit = I[14] != 0
        za = np.empty(max(a_isc.shape[0], 15))
        phia = np.empty(Wa.shape[0])
        nd = D.shape[0]
        # state (ENU order as VehicleSim.x)
        px = S[0]; py = S[1]; pz = S[2]; vx = S[3]; vy = S[4]; vz = S[5]
        ph = S[6]; th = S[7]; ps = S[8]; p = S[9]; q = S[10]; r = S[11]
        ut = S[12]; uph = S[13]; uth = S[14]; ups = S[15]; ob = S[16]
        tq0 = S[17]; tq1 = S[18]; tq2 = S[19]
        ax = S[20]; ay = S[21]; az = S[22]
        rd = S[23]; pd = S[24]; yd = S[25]; thr = S[26]; yrate = S[27]
        tilt_max = S[28]; tv = S[29]; esq = S[30]; emax = S[31]; zmax = S[32]; air = S[33]
        cmin = S[34]
        k = I[0]; on_ground = I[1] != 0; rsat_last = I[2] != 0; source = I[3]; att_cnt = I[4]
        att_steps = I[5]; sat_steps = I[6]; primed = I[7] != 0
        h = dt
        h2 = 0.5 * h
        h6 = h / 6.0
        done = 0
        i = 0
        while done < n:
            rest = (source == 0 and on_ground and pz == 0.0 and vx == 0.0 and vy == 0.0
                    and vz == 0.0)
            if not rest and d_active:
                i = k - dk0
                if i < 0 or i >= nd:
                    break                          # the disturbance table ends: back to Python
            if source == 0:
                ut = 0.0; uph = 0.0; uth = 0.0; ups = 0.0; ob = 0.0
                att_cnt = 0
                if rest:
                    ax = 0.0; ay = 0.0; az = 0.0
                    k += 1
                    done += 1
                    continue
            else:
                if att_cnt == 0:
                    att_cnt = att_every
                    if primed:
                        f0 = F[0, 0]; f1 = F[1, 0]; f2 = F[2, 0]; f3 = F[3, 0]; f4 = F[4, 0]; f5 = F[5, 0]
                    else:
                        f0 = rd; f1 = 0.0; f2 = pd; f3 = 0.0; f4 = yd; f5 = 0.0
                    (t0, t1, t2, s0, s1, s2, y0, y1, y2, fr, fr_d, fp, fp_d, fy, fy_d) = att_law(
                        PM, PV, 0, Wa, za, phia, a_kind, a_errors, a_unit, a_isc, a_lin, a_const,
                        dt_att, ph, th, ps, p, q, r, rd, pd, yd, yrate, f0, f1, f2, f3, f4, f5)
                    F[0, 0] = fr; F[1, 0] = fr_d; F[2, 0] = fp; F[3, 0] = fp_d; F[4, 0] = fy; F[5, 0] = fy_d
                    primed = True
                    ut, uph, uth, ups, ob, sat = mix_rotors(thr, t0, t1, t2, kt, kt_l, ktau, lo, hi)
                    rsat_last = sat
                    tv += abs(t0 - tq0) + abs(t1 - tq1) + abs(t2 - tq2)
                    tq0 = t0; tq1 = t1; tq2 = t2
                    att_steps += 1
                    if sat:
                        sat_steps += 1
                    if not on_ground:
                        e0 = ph - rd
                        e1 = th - pd
                        e2 = (ps - yd + PI) % TWO_PI - PI
                        e2s = e0 * e0 + e1 * e1 + e2 * e2
                        esq += e2s
                        if e2s > emax ** tw:          # CPython's float ** 2 is libm pow
                            emax = math.sqrt(e2s)
                att_cnt -= 1
            if d_active:
                dx = D[i, 0]; dy = D[i, 1]; dz = D[i, 2]; dph = D[i, 3]; dth = D[i, 4]; dps = D[i, 5]
            else:
                dx = 0.0; dy = 0.0; dz = 0.0; dph = 0.0; dth = 0.0; dps = 0.0
            (npx, npy, npz, nph, nth, nps, nvx, nvy, nvz, np_, nq, nr) = rk4(
                PM, PV, 0, px, py, pz, ph, th, ps, vx, vy, vz, p, q, r, ut, uph, uth, ups, ob,
                dx, dy, dz, dph, dth, dps, h, h2, h6)
            if npz > 0.0 or (npz == 0.0 and nvz > 0.0):      # dynamics.ground_contact
                on_ground = False
            else:
                on_ground = True
                npz = 0.0
                nvx = 0.0; nvy = 0.0
                nvz = nvz if nvz > 0.0 else 0.0
                nph = 0.0; nth = 0.0
                np_ = 0.0; nq = 0.0; nr = 0.0
            ax = (nvx - vx) * inv_dt
            ay = (nvy - vy) * inv_dt
            az = (nvz - vz) * inv_dt
            px = npx; py = npy; pz = npz; vx = nvx; vy = nvy; vz = nvz
            ph = nph; th = nth; ps = nps; p = np_; q = nq; r = nr
            k += 1
            done += 1
            if not on_ground:
                air += dt
                if pz > zmax:
                    zmax = pz
                c = math.cos(ph) * math.cos(th)
                if c < cmin:
                    cmin = c
                    tilt_max = math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))
        S[0] = px; S[1] = py; S[2] = pz; S[3] = vx; S[4] = vy; S[5] = vz
        S[6] = ph; S[7] = th; S[8] = ps; S[9] = p; S[10] = q; S[11] = r
        S[12] = ut; S[13] = uph; S[14] = uth; S[15] = ups; S[16] = ob
        S[17] = tq0; S[18] = tq1; S[19] = tq2
        S[20] = ax; S[21] = ay; S[22] = az
        S[28] = tilt_max; S[29] = tv; S[30] = esq; S[31] = emax; S[32] = zmax; S[33] = air
        S[34] = cmin
        I[0] = k; I[1] = 1 if on_ground else 0; I[2] = 1 if rsat_last else 0; I[4] = att_cnt
        I[5] = att_steps; I[6] = sat_steps; I[7] = 1 if primed else 0
        return done
