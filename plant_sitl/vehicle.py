"""The simulated vehicle: the paper's plant (eqs. 1-2, fixed-step RK4), the attitude ANN-TSMC
as its onboard attitude controller, a PX4-style position controller for the autopilot's own
modes, and ground contact. Paper frame (ENU / FLU); no wire meaning here.

One :meth:`VehicleSim.step` is one plant step (``sim.plant_rate_hz``); the attitude law runs
every ``plant_rate / attitude_controller.rate_hz`` steps, the position law (when the
autopilot flies a position reference) every ``plant_rate / 100 Hz`` steps, as in
``offline_sim.sim``. What drives the attitude law is chosen by the autopilot:

* ``motors_off()``            - disarmed or idle on the ground: no thrust, no torque;
* ``set_attitude(cmd)``       - an AttitudeThrustCmd (angles in the paper frame, thrust in N);
* ``set_position_ref(ref)``   - a RefSample flown by the position law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from offboard.config import Px4CascadeConfig
from offboard.control.compile import law
from offboard.control import AttitudeThrustCmd, Px4PositionControl, RefSample, build_attitude_law

from .disturbance import Disturbance
from .dynamics import Rk4Plant, ground_contact, mix_rotors, mixer_geometry, plant_params, tilt_rad

POSITION_RATE_HZ = 100.0
OFF, ATTITUDE, POSITION = "off", "attitude", "position"
_U_OFF = (0.0, 0.0, 0.0, 0.0, 0.0)
_ZERO3 = (0.0, 0.0, 0.0)
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_cos = math.cos


@law
def attitude_error_sq(roll: float, pitch: float, yaw: float, roll_d: float, pitch_d: float,
                      yaw_d: float) -> float:
    """Squared attitude error (roll, pitch and wrapped yaw) of the flight statistics."""
    e0 = roll - roll_d
    e1 = pitch - pitch_d
    e2 = (yaw - yaw_d + _PI) % _TWO_PI - _PI
    return e0 * e0 + e1 * e1 + e2 * e2


@dataclass
class FlightStats:
    """Ground-truth figures of the flight (for sitl_metrics.json)."""
    tilt_max_rad: float = 0.0
    torque_tv_nm: float = 0.0          # total variation of the torque command, summed over axes
    att_steps: int = 0                 # attitude-law steps while the motors ran
    rotor_sat_steps: int = 0
    att_err_sq_sum: float = 0.0        # squared attitude error (roll, pitch, wrapped yaw) sums
    att_err_max_rad: float = 0.0
    max_altitude_m: float = 0.0
    airborne_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        n = self.att_steps
        return {
            "tilt_max_rad": self.tilt_max_rad,
            "torque_total_variation_nm": self.torque_tv_nm,
            "rotor_saturation_fraction": (self.rotor_sat_steps / n) if n else 0.0,
            "attitude_rms_error_rad": math.sqrt(self.att_err_sq_sum / n) if n else 0.0,
            "attitude_max_error_rad": self.att_err_max_rad,
            "attitude_law_steps": n,
            "max_altitude_m": self.max_altitude_m,
            "flight_time_s": self.airborne_s,
        }


class VehicleSim:
    def __init__(self, cfg, initial_yaw_enu_rad: float = 0.0, controller: str = "ann-tsmc"):
        self.cfg = cfg
        hz = cfg.sim.plant_rate_hz
        self.dt = 1.0 / hz
        self._inv_dt = 1.0 / self.dt
        self.P = plant_params(cfg.plant)
        self._geo = tuple(mixer_geometry(self.P))   # exact: CPython unpacks it without an iterator
        plant = Rk4Plant(self.P, self.dt)
        self._plant_c = plant._c
        self._plant_step = plant.step
        self.controller = controller
        self.att_law = build_attitude_law(controller, cfg.attitude_controller, cfg.plant, cfg.baselines)
        # attitude_controller.law: px4: PX4's inner loop with SIH's motors gives the wrench
        self._wrench_law = getattr(self.att_law, "gives_wrench", False)
        self.att_every = max(1, int(round(hz / cfg.attitude_controller.rate_hz)))
        self.pos_every = max(1, int(round(hz / POSITION_RATE_HZ)))
        self.dt_att = self.att_every * self.dt
        self.dt_pos = self.pos_every * self.dt
        # the autopilot's own position loop: PX4's cascade with PX4's default gains
        self.pos_law = Px4PositionControl(Px4CascadeConfig(), cfg.plant)
        self.dist = Disturbance(cfg.scenario.disturbance, self.dt)
        self.x = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, initial_yaw_enu_rad, 0.0, 0.0, 0.0)
        self.k = 0
        self.on_ground = True
        self.u = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.torque = (0.0, 0.0, 0.0)
        self.rotor_sat = False
        self.acc_enu = (0.0, 0.0, 0.0)          # last step's acceleration (finite difference)
        self.source = OFF
        self.att_cmd = AttitudeThrustCmd(0.0, 0.0, initial_yaw_enu_rad, 0.0, 0.0)
        self.pos_ref: RefSample | None = None
        self.astate = self.att_law.initial_state()
        self.pstate = self.pos_law.initial_state()
        self._att_cnt = 0
        self._pos_cnt = 0
        self.stats = FlightStats()
        self._cos_tilt_min = 1.0
        self._dtab = None
        self._dk0 = 0

    # ------------------------------------------------------------------ what drives it
    def motors_off(self) -> None:
        if self.source != OFF:
            self.source = OFF
            self.astate = self.att_law.initial_state()
            self.pstate = self.pos_law.initial_state()
            self.att_cmd = AttitudeThrustCmd(0.0, 0.0, self.x[8], 0.0, 0.0)

    def set_attitude(self, cmd: AttitudeThrustCmd) -> None:
        if self.source == POSITION:
            self.pstate = self.pos_law.initial_state()
        self.source = ATTITUDE
        self.att_cmd = cmd

    def set_position_ref(self, ref: RefSample) -> None:
        if self.source != POSITION:
            self.pstate = self.pos_law.initial_state()
            self._pos_cnt = 0
        self.source = POSITION
        self.pos_ref = ref

    def set_attitude_gains(self, attitude_cfg) -> None:
        """New attitude-law parameters (PARAM_SET); the law's state is kept."""
        self.att_law = build_attitude_law(self.controller, attitude_cfg, self.cfg.plant,
                                          self.cfg.baselines)
        self._wrench_law = getattr(self.att_law, "gives_wrench", False)

    # ------------------------------------------------------------------ one plant step
    def step(self) -> None:
        x = self.x
        st = self.stats
        source = self.source
        if source == OFF:
            self.u = _U_OFF
            self._att_cnt = 0
            if self.on_ground and x[2] == 0.0 and x[3] == 0.0 and x[4] == 0.0 and x[5] == 0.0:
                # at rest on the ground with the motors off: nothing moves (ground friction
                # holds it against the disturbance), so the integrator is skipped
                self.acc_enu = _ZERO3
                self.k += 1
                return
        else:
            if source == POSITION and self.pos_ref is not None:
                if self._pos_cnt == 0:
                    self._position_law_step(x)
                self._pos_cnt -= 1
            if self._att_cnt == 0:
                self._att_cnt = self.att_every
                cmd = self.att_cmd
                tau, self.astate, diag = self.att_law.step(self.astate, (x[6:9], x[9:12]), cmd,
                                                           self.dt_att)
                if self._wrench_law:
                    ut, tau0, tau1, tau2 = tau
                    tau = (tau0, tau1, tau2)
                    sat = diag[2]
                    self.u = (ut, tau0, tau1, tau2, 0.0)
                else:
                    tau0, tau1, tau2 = tau
                    u0, u1, u2, u3, u4, sat = mix_rotors(self._geo, cmd[3], tau0, tau1, tau2)
                    self.u = (u0, u1, u2, u3, u4)
                self.rotor_sat = sat
                t0, t1, t2 = self.torque
                st.torque_tv_nm += abs(tau0 - t0) + abs(tau1 - t1) + abs(tau2 - t2)
                self.torque = tau
                st.att_steps += 1
                if sat:
                    st.rotor_sat_steps += 1
                if not self.on_ground:
                    e2s = attitude_error_sq(x[6], x[7], x[8], cmd[0], cmd[1], cmd[2])
                    st.att_err_sq_sum += e2s
                    if e2s > st.att_err_max_rad ** 2:
                        st.att_err_max_rad = math.sqrt(e2s)
            self._att_cnt -= 1
        k = self.k
        dist = self.dist
        if not dist.active:
            d = dist._zero
        else:
            i = k - self._dk0
            tab = self._dtab
            if tab is not None and 0 <= i < len(tab) and dist.gusts is None:
                d = tab[i]
            else:
                d = self._disturbance(k)
        xn = self._plant_step(x, self.u, d)
        if xn[2] > 0.0 or (xn[2] == 0.0 and xn[5] > 0.0):      # ground_contact, inlined
            on_ground = False
        else:
            xn, on_ground = ground_contact(xn)
        self.on_ground = on_ground
        inv = self._inv_dt
        self.acc_enu = ((xn[3] - x[3]) * inv, (xn[4] - x[4]) * inv, (xn[5] - x[5]) * inv)
        self.x = xn
        self.k = k + 1
        if not on_ground:
            st.airborne_s += self.dt
            if xn[2] > st.max_altitude_m:
                st.max_altitude_m = xn[2]
            c = _cos(xn[6]) * _cos(xn[7])
            if c < self._cos_tilt_min:
                self._cos_tilt_min = c
                st.tilt_max_rad = tilt_rad(xn[6], xn[7])

    def _position_law_step(self, x) -> None:
        """The position law's step (every ``pos_every`` plant steps): a new attitude command."""
        self._pos_cnt = self.pos_every
        self.att_cmd, self.pstate, _ = self.pos_law.step(
            self.pstate, (x[0:3], x[3:6], x[8]), self.pos_ref, self.dt_pos)

    _CHUNK = 1000

    def _disturbance(self, k: int) -> tuple:
        """The disturbance held over step k: ``Disturbance.at`` for gusts, else the same
        formula evaluated a chunk of steps at a time."""
        dist = self.dist                        # (active: step() asks only then)
        if dist.gusts is not None:
            return dist.at(k, k * self.dt)
        i = k - self._dk0
        if self._dtab is None or not 0 <= i < len(self._dtab):
            self._dk0 = k
            self._dtab = self._new_table(dist.rows(k, self._CHUNK, gusts=False))   # rows k ..
            i = 0
        return self._table_row(i)

    def _new_table(self, d: np.ndarray):
        """How this vehicle keeps a chunk of the table (here: rows as tuples, for step())."""
        return list(map(tuple, d.tolist()))

    def _table_row(self, i: int) -> tuple:
        return self._dtab[i]

    def finite(self) -> bool:
        return all(map(math.isfinite, self.x))
