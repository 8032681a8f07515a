"""The one encoder from the position law's output to ``SET_ATTITUDE_TARGET`` (msg 82).

Input: :class:`offboard.control.AttitudeThrustCmd` in the paper frame (ENU world / FLU body,
ZYX Euler angles, psi = 0 nose east, Newtons). Output: :class:`AttitudeTarget`, the wire's
fields: ``q_ned_frd`` (scalar-first, rotates FRD vectors into NED), ``thrust_norm`` (0..1,
through :mod:`offboard.thrust`), ``body_yaw_rate_frd_rad_s`` and ``type_mask``. Frame
conversion goes through :mod:`offboard.frames` only.

``type_mask`` always ignores the roll and pitch rates (PX4 ignores them with an attitude);
the yaw rate is sent as feed-forward only when asked (``yaw_rate_feedforward``), otherwise
it is ignored too (0x07, what MAVSDK's ``set_attitude`` sends).

Nothing non-finite or out of range gets through: every check raises :class:`SetpointError`
(angles outside their range, thrust outside [0, 1], a quaternion that is not unit, a yaw
rate beyond ``YAW_RATE_MAX_RAD_S``). :func:`attitude_target_message` re-checks the fields it
packs, so no code path can put an unchecked setpoint on the wire.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from . import frames
from .thrust import ThrustRangeError, newton_to_norm

__all__ = ["SetpointError", "AttitudeTarget", "encode_attitude_target", "check_attitude_target",
           "attitude_target_message", "attitude_target_frame", "idle_attitude_target", "TYPE_MASK_ROLL_RATE_IGNORE",
           "TYPE_MASK_PITCH_RATE_IGNORE", "TYPE_MASK_YAW_RATE_IGNORE"]

TYPE_MASK_ROLL_RATE_IGNORE = 1
TYPE_MASK_PITCH_RATE_IGNORE = 2
TYPE_MASK_YAW_RATE_IGNORE = 4
_ALLOWED_MASKS = (3, 7)

TILT_ANGLE_MAX_RAD = math.pi / 2      # |roll|, |pitch| of the command (paper Euler angles)
YAW_ANGLE_MAX_RAD = 2.0 * math.pi     # |yaw| of the command
YAW_RATE_MAX_RAD_S = 2.0 * math.pi    # |yaw-rate feed-forward|
QUAT_NORM_TOL = 1e-6


class SetpointError(ValueError):
    """A setpoint was refused before it could reach the wire."""


class AttitudeTarget(NamedTuple):
    q_ned_frd: tuple[float, float, float, float]
    thrust_norm: float
    body_yaw_rate_frd_rad_s: float
    type_mask: int


def _finite(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise SetpointError(f"{name} must be a finite number (got {v!r})")
    return float(v)


def encode_attitude_target(cmd, vehicle, *, yaw_rate_feedforward: bool = False,
                           clip_thrust: bool = False) -> AttitudeTarget:
    """Wire fields of ``cmd`` (an AttitudeThrustCmd) for the airframe ``vehicle``."""
    try:
        roll, pitch, yaw, thrust_n, yaw_rate = cmd
    except (TypeError, ValueError):
        raise SetpointError(f"not an AttitudeThrustCmd: {cmd!r}") from None
    # fast path (NaN fails every comparison, so it takes the checks that name the field)
    if not (type(roll) is float and type(pitch) is float and type(yaw) is float
            and -TILT_ANGLE_MAX_RAD <= roll <= TILT_ANGLE_MAX_RAD
            and -TILT_ANGLE_MAX_RAD <= pitch <= TILT_ANGLE_MAX_RAD
            and -YAW_ANGLE_MAX_RAD <= yaw <= YAW_ANGLE_MAX_RAD
            and type(yaw_rate) is float and -1e6 < yaw_rate < 1e6):
        _slow_checks(roll, pitch, yaw, yaw_rate)
    try:
        thrust_norm = newton_to_norm(thrust_n, vehicle, clip=clip_thrust)
    except ThrustRangeError as exc:
        raise SetpointError(str(exc)) from None
    return _encode(roll, pitch, yaw, thrust_norm, yaw_rate, yaw_rate_feedforward)


def _slow_checks(roll, pitch, yaw, yaw_rate) -> None:
    roll = _finite("roll_rad", roll)
    pitch = _finite("pitch_rad", pitch)
    yaw = _finite("yaw_rad", yaw)
    yaw_rate = _finite("yaw_rate_rad_s", yaw_rate)
    if abs(roll) > TILT_ANGLE_MAX_RAD or abs(pitch) > TILT_ANGLE_MAX_RAD:
        raise SetpointError(f"roll/pitch must be within +-pi/2 (got {roll!r}, {pitch!r})")
    if abs(yaw) > YAW_ANGLE_MAX_RAD:
        raise SetpointError(f"yaw_rad must be within +-2 pi (got {yaw!r})")


def _encode(roll, pitch, yaw, thrust_norm, yaw_rate, yaw_rate_feedforward) -> AttitudeTarget:
    q = frames.q_ned_frd_from_paper_euler(roll, pitch, yaw)
    if yaw_rate_feedforward:
        # the paper's yaw rate is about world up; PX4 wants it about body z (down, FRD)
        rates_flu = frames.body_rates_flu_from_euler_rates((roll, pitch, yaw), (0.0, 0.0, yaw_rate))
        body_yaw_rate = frames.flu_to_frd(rates_flu)[2]
        mask = TYPE_MASK_ROLL_RATE_IGNORE | TYPE_MASK_PITCH_RATE_IGNORE
    else:
        body_yaw_rate = 0.0
        mask = TYPE_MASK_ROLL_RATE_IGNORE | TYPE_MASK_PITCH_RATE_IGNORE | TYPE_MASK_YAW_RATE_IGNORE
    return check_attitude_target(AttitudeTarget(q, thrust_norm, body_yaw_rate, mask))


def idle_attitude_target(yaw_paper_rad: float) -> AttitudeTarget:
    """Level attitude at the given heading with zero thrust (the stream before take-off)."""
    yaw = _finite("yaw_rad", yaw_paper_rad)
    q = frames.q_ned_frd_from_paper_euler(0.0, 0.0, yaw)
    return check_attitude_target(AttitudeTarget(q, 0.0, 0.0, 7))


def check_attitude_target(sp: AttitudeTarget) -> AttitudeTarget:
    """``sp`` unchanged if every field is finite and in range, else SetpointError."""
    try:                    # fast path; NaN and inf fail a comparison and take the long one
        q0, q1, q2, q3 = sp.q_ned_frd
        t = sp.thrust_norm
        r = sp.body_yaw_rate_frd_rad_s
        if (type(q0) is float and type(q1) is float and type(q2) is float and type(q3) is float
                and abs(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3 - 1.0) <= QUAT_NORM_TOL
                and type(t) is float and 0.0 <= t <= 1.0
                and type(r) is float and -YAW_RATE_MAX_RAD_S <= r <= YAW_RATE_MAX_RAD_S
                and sp.type_mask in _ALLOWED_MASKS):
            return sp
    except (TypeError, ValueError):
        pass
    return _check_slow(sp)


def _check_slow(sp: AttitudeTarget) -> AttitudeTarget:
    q = sp.q_ned_frd
    if len(q) != 4:
        raise SetpointError(f"q_ned_frd must have 4 elements (got {q!r})")
    for i, c in enumerate(q):
        _finite(f"q_ned_frd[{i}]", c)
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise SetpointError(f"q_ned_frd must be a unit quaternion (norm {n!r})")
    t = _finite("thrust_norm", sp.thrust_norm)
    if not 0.0 <= t <= 1.0:
        raise SetpointError(f"thrust_norm must be in [0, 1] (got {t!r})")
    r = _finite("body_yaw_rate_frd_rad_s", sp.body_yaw_rate_frd_rad_s)
    if abs(r) > YAW_RATE_MAX_RAD_S:
        raise SetpointError(f"body_yaw_rate_frd_rad_s must be within +-{YAW_RATE_MAX_RAD_S:.4g} "
                            f"rad/s (got {r!r})")
    if sp.type_mask not in _ALLOWED_MASKS:
        raise SetpointError(f"type_mask must be one of {_ALLOWED_MASKS} (got {sp.type_mask!r})")
    return sp


def _check_wire(sp: AttitudeTarget, time_boot_ms) -> None:
    check_attitude_target(sp)
    if not isinstance(time_boot_ms, int) or not 0 <= time_boot_ms <= 0xFFFFFFFF:
        raise SetpointError(f"time_boot_ms must be a u32 integer (got {time_boot_ms!r})")


def attitude_target_message(mav, sp: AttitudeTarget, time_boot_ms: int, target_system: int,
                            target_component: int):
    """The pymavlink SET_ATTITUDE_TARGET message for ``sp`` (checked again here)."""
    _check_wire(sp, time_boot_ms)
    return mav.set_attitude_target_encode(time_boot_ms, target_system, target_component,
                                          sp.type_mask, list(sp.q_ned_frd), 0.0, 0.0,
                                          sp.body_yaw_rate_frd_rad_s, sp.thrust_norm)


def attitude_target_frame(encoder, sp: AttitudeTarget, time_boot_ms: int, target_system: int,
                          target_component: int) -> bytes:
    """The SET_ATTITUDE_TARGET frame for ``sp`` (checked again here), from ``encoder`` (an
    :class:`offboard.transport.fastframe.AttitudeTargetEncoder` on the link's codec): the
    bytes :func:`attitude_target_message` + ``MavCodec.encode`` give, without building the
    pymavlink message."""
    _check_wire(sp, time_boot_ms)
    return encoder.encode(time_boot_ms, target_system, target_component, sp.type_mask,
                          sp.q_ned_frd, 0.0, 0.0, sp.body_yaw_rate_frd_rad_s, sp.thrust_norm)
