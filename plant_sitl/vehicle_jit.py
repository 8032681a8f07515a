"""The SITL's vehicle stepped by a compiled kernel (numba; ``sitl.physics_backend``).

:class:`JitVehicleSim` is a :class:`plant_sitl.vehicle.VehicleSim` whose plant steps run in
:func:`vehicle_kernel`, n steps per call, bit-identical to ``VehicleSim.step`` (the tests
step both side by side). The kernel, a plain function compiled by
``offboard.control.compile.kernel``, calls the laws every simulator calls (``attitude_tsmc``
and ``mix_rotors``, or with ``attitude_controller.law: px4`` PX4's inner loop
``px4_inner_euler_step``; ``rk4_step``) and adds what ``VehicleSim.step`` does around them: the
attitude-loop divider, ground contact, the disturbance table, acc_enu, the torque, input and
rotor-saturation records, and :class:`FlightStats`.

What stays Python: the PX4 cascade of the autopilot's own modes (run every ``pos_every``
steps, between two kernel calls, exactly where ``step`` runs it), gust disturbances (a
vehicle with gusts steps in Python), and everything the autopilot and the wire see (they read
the same attributes as before, written back after every call). The attitude law's state
(weights, command filter) lives in arrays while compiled; reading ``astate`` converts it back
exactly (floats to floats), assigning it (``motors_off``) converts it in. PX4's inner-loop
state (a ``Px4InnerState``) goes into the kernel and comes back out of it as it is.

The kernel is compiled once per law: the px4 law's arguments are None for the sliding-mode
law and the other way round, and numba drops the branch of the law whose gains are None
before it types the kernel, so each law's machine code holds that law only.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.control.attitude import AttitudeLawState, attitude_tsmc, filter_start
from offboard.control.compile import for_kernel, kernel, numba_available
from offboard.control.px4_inner import Px4InnerLoop, px4_inner_euler_step

from .dynamics import ground_contact, mix_rotors, mixer_geometry, rk4_step, tilt_rad
from .vehicle import ATTITUDE, OFF, POSITION, FlightStats, VehicleSim, attitude_error_sq

AVAILABLE = numba_available()
_SOURCE = {OFF: 0, ATTITUDE: 1, POSITION: 2}
# float state S: x (12, ENU), u (5), torque (3), acc_enu (3), att_cmd (5), stats (7)
_NS = 35
# int state I: k, on_ground, rotor_sat, source, att_cnt, att_steps, rotor_sat_steps, primed,
# -, disturbance table's first step, att_every, disturbance active
_NI = 16
# float constants K: dt, dt_att, 1/dt, 2.0, px4 law: full-scale thrust N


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
    to Python for what the kernel does not implement (a controller other than ann-tsmc, unless
    ``attitude_controller.law: px4`` makes the attitude law PX4's inner loop for any)."""
    choice = cfg.sitl.physics_backend if backend is None else backend
    be = backend_for(choice)
    if be == "jit" and choice == "auto" and not _compiled_law(cfg, controller):
        be = "python"
    if be == "jit":                              # JitVehicleSim refuses a law it has not
        return JitVehicleSim(cfg, initial_yaw_enu_rad, controller)
    return VehicleSim(cfg, initial_yaw_enu_rad, controller)


def _compiled_law(cfg, controller: str) -> bool:
    """Whether the kernel runs this vehicle's attitude law (build_attitude_law's choice)."""
    return controller == "ann-tsmc" or cfg.attitude_controller.law == "px4"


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
        if not _compiled_law(cfg, controller):
            raise ValueError(f"the compiled vehicle implements ann-tsmc and law px4 only "
                             f"(got {controller!r})")
        self._law_in_arrays = False
        self._S = np.zeros(_NS)
        self._I = np.zeros(_NI, dtype=np.int64)
        self._K = np.zeros(8)
        self._cx = self._cu = self._ctq = self._cacc = None
        self._cmd_packed = None
        super().__init__(cfg, initial_yaw_enu_rad, controller)
        self.stats = _KernelStats(self._S, self._I)
        self._px4 = isinstance(self.att_law, Px4InnerLoop)
        nodes = 0 if self._px4 else self.att_law.rbf.nodes
        self._Wa = np.zeros((3, nodes))
        self._F = np.zeros(6)
        self._dtab = np.zeros((0, 6))
        self._gusts = self.dist.gusts is not None
        K = self._K
        K[0] = self.dt
        K[1] = self.dt_att
        K[2] = self._inv_dt
        K[3] = 2.0                                   # an exponent the compiler cannot see
        I = self._I
        I[10] = self.att_every
        I[11] = 1 if self.dist.active else 0
        self._pack(cfg.attitude_controller)
        self._kernel_call(0)                         # compile / load the kernel now

    # ------------------------------------------------------------------ law constants + state
    def _pack(self, attitude_cfg) -> None:
        law = self.att_law
        if self._px4:                            # vehicle_kernel's arguments ag .. phia: None
            self._args = (None, None, None, None, None, None, self._plant_c, None,
                          for_kernel(law.gains))
            self._K[4] = law.full_n
            return
        self._args = (self._Wa, self._F, for_kernel(law.gains), law.filter.matrix(self.dt_att),
                      np.empty(law.rbf.n_inputs), np.empty(law.rbf.nodes), self._plant_c,
                      for_kernel(mixer_geometry(self.P)), None)

    def set_attitude_gains(self, attitude_cfg) -> None:
        state = self.astate                      # the law's state is kept (exact copy)
        super().set_attitude_gains(attitude_cfg)
        self._pack(attitude_cfg)
        self.astate = state

    @property
    def astate(self) -> AttitudeLawState:
        if self._law_in_arrays:
            W = self._Wa
            w = (tuple(W[0].tolist()), tuple(W[1].tolist()), tuple(W[2].tolist()))
            self._astate = AttitudeLawState(w, tuple(self._F.tolist()), bool(self._I[7]))
            self._law_in_arrays = False
        return self._astate

    @astate.setter
    def astate(self, state: AttitudeLawState) -> None:
        self._astate = state
        self._law_in_arrays = False

    def _law_to_arrays(self) -> None:
        if self._px4:                            # its state goes through the kernel as it is
            return
        s = self._astate
        W = self._Wa
        for j in range(3):
            W[j] = s.weights[j]
        self._F[:] = s.filt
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
                if self._pos_cnt == 0:          # as VehicleSim.step
                    self._position_law_step(self.x)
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
        f = _kernel()
        px4 = self._px4
        done, ps = f(n, S, I, self._K, self._dtab, *self._args, self._astate if px4 else None)
        while done < n:                          # the disturbance table ends: the next chunk
            self._disturbance(int(I[0]))
            m, ps = f(n - done, S, I, self._K, self._dtab, *self._args, ps)
            done += m
        if px4:
            self._astate = ps
        self._cx = self._cu = self._ctq = self._cacc = None


_compiled = {}


def _kernel():
    if "f" not in _compiled:
        _compiled["f"] = kernel(vehicle_kernel)
    return _compiled["f"]


def vehicle_kernel(n, S, I, K, D, Wa, F, ag, fm, za, phia, pc, geo, pg, ps):
    """Up to n steps of VehicleSim.step; returns (the steps done, PX4's inner-loop state):
    fewer steps when the disturbance table D, rows k - dk0, ends (the caller extends it and
    calls again). The attitude law: PX4's inner loop (gains ``pg``, state ``ps``) when ``pg``
    is given, else the ANN-TSMC (gains ``ag``, weights ``Wa``, filter ``F``, ``fm``, scratch
    ``za``, ``phia``) and the mixer (``geo``); the other law's arguments are None."""
    dt = K[0]; dt_att = K[1]; inv_dt = K[2]; tw = K[3]; full_n = K[4]
    dk0 = I[9]; att_every = I[10]; d_active = I[11] != 0
    nd = D.shape[0]
    x = (S[0], S[1], S[2], S[3], S[4], S[5], S[6], S[7], S[8], S[9], S[10], S[11])
    u = (S[12], S[13], S[14], S[15], S[16])
    tq0 = S[17]; tq1 = S[18]; tq2 = S[19]
    ax = S[20]; ay = S[21]; az = S[22]
    rd = S[23]; pd = S[24]; yd = S[25]; thr = S[26]; yrate = S[27]
    tilt_max = S[28]; tv = S[29]; esq = S[30]; emax = S[31]; zmax = S[32]; air = S[33]
    cmin = S[34]
    k = I[0]; on_ground = I[1] != 0; rsat_last = I[2] != 0; source = I[3]; att_cnt = I[4]
    att_steps = I[5]; sat_steps = I[6]; primed = I[7] != 0
    done = 0
    i = 0
    zero6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    while done < n:
        rest = source == 0 and on_ground and x[2] == 0.0 and x[3] == 0.0 and x[4] == 0.0 and x[5] == 0.0
        if not rest and d_active:
            i = k - dk0
            if i < 0 or i >= nd:
                break                          # the disturbance table ends: back to Python
        if source == 0:
            u = (0.0, 0.0, 0.0, 0.0, 0.0)
            att_cnt = 0
            if rest:
                ax = 0.0; ay = 0.0; az = 0.0
                k += 1
                done += 1
                continue
        else:
            if att_cnt == 0:
                att_cnt = att_every
                # one law per compiled kernel: numba drops the branch whose gains are None
                if ag is not None:
                    if primed:
                        f0 = F[0]; f1 = F[1]; f2 = F[2]; f3 = F[3]; f4 = F[4]; f5 = F[5]
                    else:
                        f0, f1, f2, f3, f4, f5 = filter_start(rd, pd, yd)
                    (t0, t1, t2, _, _, _, _, _, _, _, _, F[0], F[1], F[2], F[3], F[4], F[5]) = attitude_tsmc(
                        ag, Wa[0], Wa[1], Wa[2], za, phia, fm, x[6], x[7], x[8], x[9], x[10], x[11],
                        rd, pd, yd, yrate, f0, f1, f2, f3, f4, f5, dt_att, True)
                    primed = True
                    u0, u1, u2, u3, u4, sat = mix_rotors(geo, thr, t0, t1, t2)
                    u = (u0, u1, u2, u3, u4)
                if pg is not None:               # PX4's inner loop gives the rotors' wrench
                    ps, w, _, sat = px4_inner_euler_step(
                        pg, full_n, ps, x[6], x[7], x[8], (x[9], x[10], x[11]),
                        (rd, pd, yd, thr, yrate), dt_att, False)
                    t0 = w[1]; t1 = w[2]; t2 = w[3]
                    u = (w[0], t0, t1, t2, 0.0)
                rsat_last = sat
                tv += abs(t0 - tq0) + abs(t1 - tq1) + abs(t2 - tq2)
                tq0 = t0; tq1 = t1; tq2 = t2
                att_steps += 1
                if sat:
                    sat_steps += 1
                if not on_ground:
                    e2s = attitude_error_sq(x[6], x[7], x[8], rd, pd, yd)
                    esq += e2s
                    if e2s > emax ** tw:          # CPython's float ** 2 is libm pow
                        emax = math.sqrt(e2s)
            att_cnt -= 1
        d = (D[i, 0], D[i, 1], D[i, 2], D[i, 3], D[i, 4], D[i, 5]) if d_active else zero6
        xn = rk4_step(pc, dt, x, u, d)
        if xn[2] > 0.0 or (xn[2] == 0.0 and xn[5] > 0.0):
            on_ground = False
        else:
            xn, on_ground = ground_contact(xn)
        ax = (xn[3] - x[3]) * inv_dt
        ay = (xn[4] - x[4]) * inv_dt
        az = (xn[5] - x[5]) * inv_dt
        x = xn
        k += 1
        done += 1
        if not on_ground:
            air += dt
            if x[2] > zmax:
                zmax = x[2]
            c = math.cos(x[6]) * math.cos(x[7])
            if c < cmin:
                cmin = c
                tilt_max = tilt_rad(x[6], x[7])
    for j in range(12):
        S[j] = x[j]
    for j in range(5):
        S[12 + j] = u[j]
    S[17] = tq0; S[18] = tq1; S[19] = tq2
    S[20] = ax; S[21] = ay; S[22] = az
    S[28] = tilt_max; S[29] = tv; S[30] = esq; S[31] = emax; S[32] = zmax; S[33] = air
    S[34] = cmin
    I[0] = k; I[1] = 1 if on_ground else 0; I[2] = 1 if rsat_last else 0; I[4] = att_cnt
    I[5] = att_steps; I[6] = sat_steps; I[7] = 1 if primed else 0
    return done, ps
