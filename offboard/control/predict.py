"""Delay compensation for the position loop: predict the state at the time the new command
will act, from the commands still in flight (a model-based predictor in the spirit of a Smith
predictor; not in the paper, which assumes no delay).

A setpoint computed from the sample taken at vehicle time t_k reaches the attitude loop at
about t_k + H, H being the loop's total delay in vehicle time (telemetry transit, the daemon,
setpoint transit; the daemon measures it with TIMESYNC, see ``offboard.daemon``). So the
command computed now, from the sample at t, acts from t + H, and between t and t + H the
vehicle is driven by the commands of the samples t_k in (t - H, t], each from t_k + H on.
:func:`predict` integrates the translational model of eq. 1a over that interval with those
commands' thrust vectors (eq. 3) and the drag the law believes:

    p_dot = v,   v_dot = u_T R(phi_d, theta_d, psi_d) e_3 / m - g e_3 - (k / m) v

The attitude loop's own lag is neglected by default (the bundled SITL's is several times
faster than the position loop); an autopilot whose attitude follows late (PX4 SIH at its
defaults: about 0.2 s) is modelled as that pure delay added to H (``daemon.inner_loop_delay_s``).
A mismatch between the model and the vehicle (mass, drag, wind) can be estimated as a constant
acceleration by :func:`observe_bias` and added to every command's (``daemon.predictor_bias_rad_s``).
Pure: the history is an immutable sequence of (t_ms, a_x, a_y, a_z) with the thrust
acceleration of each command (:func:`thrust_accel`), oldest first.
"""

from __future__ import annotations

from typing import Sequence

from .position import attitude_to_thrust_vector

Accel = tuple[float, float, float, float]     # (t_ms, a_x, a_y, a_z): thrust / m, ENU, m/s^2


def thrust_accel(roll: float, pitch: float, yaw: float, thrust_n: float, mass_kg: float,
                 gravity_m_s2: float) -> tuple[float, float, float]:
    """The acceleration a command asks for without drag: u_T R e_3 / m - g e_3 (eq. 3)."""
    ax, ay, az = attitude_to_thrust_vector(roll, pitch, yaw, thrust_n / mass_kg)
    return ax, ay, az - gravity_m_s2


def _active_index(history: Sequence[Accel], t_ms: float, horizon_ms: float) -> int:
    """1 + the index of the entry active at ``t_ms`` (the last one with t_k + H <= t_ms);
    0 before the first."""
    i = len(history)
    while i > 0 and history[i - 1][0] + horizon_ms > t_ms:
        i -= 1
    return i


def predict(pos: Sequence[float], vel: Sequence[float], t_ms: float, horizon_ms: float,
            history: Sequence[Accel], k_over_m: Sequence[float],
            bias: Sequence[float] | None = None):
    """(pos, vel) at ``t_ms + horizon_ms`` from the sample (pos, vel) at ``t_ms``.

    The command of history entry t_k acts on [t_k + H, next entry's t_k + H). Before the
    oldest entry's start the vehicle is taken as unforced (no thrust history yet: a = -k v).
    ``bias`` (an acceleration, :func:`observe_bias`) is added to every command's. Returns the
    inputs unchanged when ``horizon_ms`` <= 0.
    """
    if horizon_ms <= 0.0:
        return pos, vel
    px, py, pz = pos
    vx, vy, vz = vel
    kx, ky, kz = k_over_m
    bx0, by0, bz0 = bias if bias is not None else (0.0, 0.0, 0.0)
    end = t_ms + horizon_ms
    i = _active_index(history, t_ms, horizon_ms)
    if i > 0:
        _, ax, ay, az = history[i - 1]
    else:
        ax = ay = az = 0.0
    t = t_ms
    while t < end:
        t_next = history[i][0] + horizon_ms if i < len(history) else end
        if t_next > end:
            t_next = end
        h = (t_next - t) * 1e-3
        if h > 0.0:
            if bias is None:
                bx, by, bz = ax - kx * vx, ay - ky * vy, az - kz * vz
            else:
                bx, by, bz = ax + bx0 - kx * vx, ay + by0 - ky * vy, az + bz0 - kz * vz
            px += h * (vx + 0.5 * h * bx)
            py += h * (vy + 0.5 * h * by)
            pz += h * (vz + 0.5 * h * bz)
            vx += h * bx
            vy += h * by
            vz += h * bz
        t = t_next
        if i < len(history):
            _, ax, ay, az = history[i]
            i += 1
    return (px, py, pz), (vx, vy, vz)


def active_accel(history: Sequence[Accel], t_ms: float, horizon_ms: float) -> tuple[float, float, float]:
    """The thrust acceleration acting at ``t_ms`` by the predictor's model: that of the last
    entry with t_k + H <= t_ms (zero before the first)."""
    i = _active_index(history, t_ms, horizon_ms)
    if i == 0:
        return 0.0, 0.0, 0.0
    _, ax, ay, az = history[i - 1]
    return ax, ay, az


def observe_bias(v_model: Sequence[float], bias: Sequence[float], vel: Sequence[float],
                 accel: Sequence[float], k_over_m: Sequence[float], dt: float, w_rad_s: float):
    """One step of a velocity observer with a constant-acceleration disturbance state, the
    model's mismatch (mass, drag, wind): v_m' = a + b - (k/m) v + 2 w (v - v_m), b' = w^2
    (v - v_m) (critically damped at ``w_rad_s``). ``accel`` is the thrust acceleration the
    model says acts now (:func:`active_accel`); ``vel`` the measured velocity. Returns the new
    (v_model, bias); :func:`predict` adds ``bias`` to every command's acceleration."""
    l1, l2 = 2.0 * w_rad_s, w_rad_s * w_rad_s
    vm, b = [], []
    for i in range(3):
        innov = vel[i] - v_model[i]
        vm.append(v_model[i] + dt * (accel[i] + bias[i] - k_over_m[i] * vel[i] + l1 * innov))
        b.append(bias[i] + dt * l2 * innov)
    return tuple(vm), tuple(b)


def observe_position(state, pos: Sequence[float], accel: Sequence[float],
                     k_over_m: Sequence[float], dt: float, w_rad_s: float):
    """One step of a position observer with velocity and constant-acceleration disturbance
    states, fed the reported position only (not the reported velocity):
    p' = v + 3 w e,  v' = a + b - (k/m) v + 3 w^2 e,  b' = w^3 e  with e = pos - p (triple pole
    at ``w_rad_s``); ``accel`` the thrust acceleration the model says acts now
    (:func:`active_accel`). Its velocity is the derivative of the reported position by the
    model, so it is consistent with the position whatever the reported velocity's error.
    ``state`` is (p, v, b). Returns the new state; :func:`predict` takes its v and b."""
    p, v, b = state
    l1, l2, l3 = 3.0 * w_rad_s, 3.0 * w_rad_s * w_rad_s, w_rad_s ** 3
    pn, vn, bn = [], [], []
    for i in range(3):
        e = pos[i] - p[i]
        pn.append(p[i] + dt * (v[i] + l1 * e))
        vn.append(v[i] + dt * (accel[i] + b[i] - k_over_m[i] * v[i] + l2 * e))
        bn.append(b[i] + dt * l3 * e)
    return tuple(pn), tuple(vn), tuple(bn)
