"""The daemon's thrust map: Newtons (what the position law outputs) <-> normalised thrust
(MAVLink ``SET_ATTITUDE_TARGET.thrust``, 0..1). Converted once, at the edge of the daemon.

Two models, chosen by ``vehicle.thrust_model.kind``:

* ``hover``:     thrust_norm = thrust_n * hover_thrust_norm / weight_n   (linear through the
  hover point, what PX4's MPC_THR_HOVER assumes; weight_n = mass_kg * gravity_m_s2)
* ``rotor_max``: thrust_norm = thrust_n / (4 * rotor_thrust_max_n)      (linear in the
  per-rotor maximum, e.g. PX4 SIH's SIH_T_MAX: 1 kg * g / (4 * 5 N) = 0.49)

PX4 applies no hover compensation in attitude offboard, so the airframe's own value matters.
The SITL inverts the map with its own code (``plant_sitl``), never with this module.
"""

from __future__ import annotations

import math

__all__ = ["ThrustRangeError", "full_scale_thrust_n", "newton_to_norm", "norm_to_newton"]


class ThrustRangeError(ValueError):
    """A thrust that is non-finite or outside what the thrust model can express."""


def full_scale_thrust_n(model) -> float:
    """Newtons at thrust_norm = 1 for an :class:`offboard.config.AirframeConfig`."""
    tm = model.thrust_model
    if tm.kind == "hover":
        return model.weight_n / tm.hover_thrust_norm
    if tm.kind == "rotor_max":
        if model.rotor_thrust_max_n is None:
            raise ThrustRangeError("thrust model 'rotor_max' needs rotor_thrust_max_n")
        return 4.0 * model.rotor_thrust_max_n
    raise ThrustRangeError(f"unknown thrust model {tm.kind!r}")


def newton_to_norm(thrust_n: float, model, *, clip: bool = False) -> float:
    """Normalised thrust (0..1) of ``thrust_n`` Newtons.

    Non-finite or negative input always raises :class:`ThrustRangeError`. Above full scale it
    raises too, unless ``clip`` (then the result is 1.0).
    """
    if not isinstance(thrust_n, (int, float)) or not math.isfinite(thrust_n):
        raise ThrustRangeError(f"thrust_n must be a finite number (got {thrust_n!r})")
    if thrust_n < 0.0:
        raise ThrustRangeError(f"thrust_n must be >= 0 N (got {thrust_n!r})")
    full = full_scale_thrust_n(model)
    norm = thrust_n / full
    if norm > 1.0:
        if not clip:
            raise ThrustRangeError(f"thrust_n = {thrust_n:.6g} N is above the full-scale "
                                   f"{full:.6g} N of the '{model.thrust_model.kind}' model")
        norm = 1.0
    return norm


def norm_to_newton(thrust_norm: float, model) -> float:
    """Newtons of a normalised thrust in [0, 1]; anything else raises ThrustRangeError."""
    if not isinstance(thrust_norm, (int, float)) or not math.isfinite(thrust_norm) \
            or not 0.0 <= thrust_norm <= 1.0:
        raise ThrustRangeError(f"thrust_norm must be a finite number in [0, 1] (got {thrust_norm!r})")
    return thrust_norm * full_scale_thrust_n(model)
