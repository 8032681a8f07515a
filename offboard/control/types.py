"""Value types shared by the control laws. Paper frame: world ENU, body FLU, ZYX Euler angles
(roll phi about body x, pitch theta about body y, yaw psi about world z; psi = 0 is nose east).

Everything here is an immutable NamedTuple of floats (or tuples of floats), so a law's state
can be stepped, compared, copied and replayed freely, and a batch implementation can hold the
same fields as arrays with a leading batch axis. :class:`Law` is the law classes' base.
"""

from __future__ import annotations

from typing import NamedTuple

Vec3 = tuple[float, float, float]


class RefSample(NamedTuple):
    """A trajectory sample in the paper frame (ENU)."""
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    acc_enu_m_s2: Vec3
    yaw_rad: float
    yaw_rate_rad_s: float


class PositionMeas(NamedTuple):
    """What the position loop sees: position and velocity (ENU), and the current yaw."""
    pos_enu_m: Vec3
    vel_enu_m_s: Vec3
    yaw_rad: float


class AttitudeMeas(NamedTuple):
    """What the attitude loop sees: Euler angles and Euler-angle rates (paper model, eq. 1b)."""
    euler_rad: Vec3
    euler_rate_rad_s: Vec3


class AttitudeThrustCmd(NamedTuple):
    """The seam between the loops (and, converted at the edge, SET_ATTITUDE_TARGET)."""
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    yaw_rate_rad_s: float = 0.0


class LawDiag(NamedTuple):
    """Per-step diagnostics of a sliding-mode law (for traces and figures)."""
    s: Vec3            # sliding variable per axis
    nn_out: Vec3       # network output W^T Phi (zeros for model-based laws)
    saturated: bool    # an output limit (thrust, tilt, torque) was active


class Law:
    """What the law classes share: ``reset`` gives the initial state, like PX4's
    resetIntegral() (forget what was learnt: weights, integrals, filters)."""

    def reset(self, state=None):
        return self.initial_state()
