"""The daemon's control step: the position law on one position sample, with what is around it
when the loop delay is compensated (the delay measured by TIMESYNC, the commands in flight, the
position/bias observers and the predictor of offboard.control.predict) and the roll/pitch
low-pass. :class:`ControlStep` owns that state; the clocks, the phases and the setpoint's
encoding stay with :class:`offboard.daemon.DaemonCore`, which calls :meth:`ControlStep.step`
once per position sample it flies on.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from typing import Optional

from .control import build_position_law, drift_kf
from .control.attitude import lowpass_roll_pitch
from .control.predict import active_accel, observe_bias, predict, thrust_accel


class ControlStep:
    def __init__(self, cfg):
        d = cfg.daemon
        self.d = d
        self.law = build_position_law("ann-tsmc", cfg.position_controller, cfg.vehicle, cfg.baselines)
        self.law_state = self.law.initial_state()
        # the loop delay (TIMESYNC) and the commands in flight, for the predictor
        self._k_over_m = tuple(k / cfg.vehicle.mass_kg for k in cfg.vehicle.drag_lin_n_s_m)
        self._mass_g = (cfg.vehicle.mass_kg, cfg.vehicle.gravity_m_s2)
        self._accels: deque = deque(maxlen=int(math.ceil((d.delay_max_s + d.inner_loop_delay_s)
                                                         / d.dt_min_s)) + 2)
        self._ts_pending: deque = deque(maxlen=8)
        self._delays_ms: deque = deque(maxlen=5)
        self.delay_ms = 0.0              # the median of the last replies, vehicle time
        self._inner_ms = d.inner_loop_delay_s * 1000.0   # the autopilot's attitude lag
        self._bias_w = d.predictor_bias_rad_s
        self._v_model = None             # the bias observer's velocity, and its bias estimate
        self._bias = (0.0, 0.0, 0.0)
        self._att_f = None               # the low-passed (roll, pitch) sent
        self._pobs_w = d.position_observer_rad_s
        self._pobs = None                # the position observer's (p, v, b)
        self._kf_gains = drift_kf.daemon_gains(d.estimator_model, self._k_over_m, cfg.position_controller.rate_hz)
        self._kf = None                  # the drift filter's state (daemon.estimator_model)
        self._kf_b_gain = d.estimator_model.predictor_bias_gain
        self._kf_blend = d.estimator_model.velocity_blend
        self._next_timesync_tb: Optional[float] = None
        self.timesync_sent = 0
        self.timesync_replies = 0
        self.timesync_rejected = 0

    def step(self, ref_fn, t0_tb, tb, pos, vel, dt, adapt: bool, airborne: bool, origin_enu, yaw: float):
        """One law step on the sample at ``tb`` against the reference ``ref_fn`` (seconds
        since vehicle time ``t0_tb``), traced at ``tb``. With delay compensation (once
        TIMESYNC measured the delay H) the law sees the state predicted at tb + H, when its
        setpoint will act, never below the take-off point (the ground holds the vehicle up),
        and the reference at tb + H. Returns (reference, the reported velocity, command, the
        law's diagnostics)."""
        ref = ref_fn((tb - t0_tb) / 1000.0)
        vel_rep = vel                    # traced; the law may use the observer's
        if not airborne:                 # on the ground: forget what was learnt
            self.law_state = self.law.initial_state()
        h = self.delay_ms + self._inner_ms
        if h > 0.0 and self.d.delay_compensation and origin_enu is not None:
            bias = None
            if self._kf_gains is not None or self._pobs_w > 0.0:
                vel, bias, self._kf, self._pobs = drift_kf.position_inputs(
                    self._kf, self._kf_gains, self._pobs, self._pobs_w, pos, vel,
                    active_accel(self._accels, tb, h), self._k_over_m, dt, airborne,
                    self._kf_b_gain, self._kf_blend)
            elif self._bias_w > 0.0:
                if self._v_model is None or not airborne:
                    self._v_model, self._bias = vel, (0.0, 0.0, 0.0)
                else:
                    self._v_model, self._bias = observe_bias(
                        self._v_model, self._bias, vel, active_accel(self._accels, tb, h),
                        self._k_over_m, dt, self._bias_w)
                bias = self._bias
            p, v = predict(pos, vel, tb, h, self._accels, self._k_over_m, bias)
            z0 = origin_enu[2]
            if p[2] < z0:
                p, v = (p[0], p[1], z0), (v[0], v[1], v[2] if v[2] > 0.0 else 0.0)
            meas, law_ref = (p, v, yaw), ref_fn((tb + h - t0_tb) / 1000.0)
        else:
            meas, law_ref = (pos, vel, yaw), ref
        if not airborne:
            # hold the heading on the ground, as PX4 does for a landed vehicle: friction holds
            # the yaw, and a yaw demand the vehicle cannot follow winds up the attitude law
            # until the rotors saturate, which caps the thrust at lift-off
            law_ref = law_ref._replace(yaw_rad=yaw, yaw_rate_rad_s=0.0)
        cmd, self.law_state, diag = self.law.step(self.law_state, meas, law_ref, dt, adapt=adapt)
        fhz = self.d.attitude_filter_hz
        if fhz > 0.0:                    # on the ground: the filter starts again
            self._att_f = lowpass_roll_pitch(self._att_f if airborne else None,
                                             cmd.roll_rad, cmd.pitch_rad, dt, fhz)
            cmd = cmd._replace(roll_rad=self._att_f[0], pitch_rad=self._att_f[1])
        if self.d.delay_compensation:
            self._accels.append((tb,) + thrust_accel(cmd[0], cmd[1], cmd[2], cmd[3], *self._mass_g))
        return ref, vel_rep, cmd, diag

    def on_timesync(self, m) -> None:
        """A reply to one of our TIMESYNC requests: its ts1 is the time_boot_ms (in ns) of
        the sample whose setpoint went out just before it, its tc1 the vehicle's time (ns)
        when the request arrived, so tc1 - ts1 is the loop's delay in vehicle time."""
        if m.tc1 == 0:
            return                      # the autopilot's own request: we do not sync its clock
        ts1 = m.ts1
        if ts1 not in self._ts_pending:
            self.timesync_rejected += 1     # not ours, or a duplicate
            return
        self._ts_pending.remove(ts1)
        h = (m.tc1 - ts1) / 1e6
        if not 0.0 <= h <= self.d.delay_max_s * 1000.0:
            self.timesync_rejected += 1
            return
        self.timesync_replies += 1
        self._delays_ms.append(h)
        self.delay_ms = statistics.median(self._delays_ms)

    def timesync_due(self, tb: int) -> Optional[int]:
        """After the setpoint of the sample at ``tb``: the ts1 (ns) of a TIMESYNC request to
        send right behind it (at timesync_rate_hz, with delay compensation), or None."""
        if self.d.delay_compensation and (self._next_timesync_tb is None or tb >= self._next_timesync_tb):
            # right behind the setpoint, stamped with its sample's time (ns): the reply's tc1
            # is the vehicle time when both arrived (PX4 answers any tc1 = 0 request)
            self._next_timesync_tb = tb + 1000.0 / self.d.timesync_rate_hz
            ts1 = tb * 1_000_000
            self._ts_pending.append(ts1)
            self.timesync_sent += 1
            return ts1
        return None
