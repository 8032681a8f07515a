"""Pure control laws (no clock, no I/O): ``step(state, measurement, reference, dt)`` returns
``(command, new_state, diagnostics)``. Paper frame: world ENU, body FLU.

``CONTROLLERS`` names the selectable pairs (position law, attitude law):

* ``ann-tsmc``    the paper: RBF-network terminal sliding mode in both loops (eqs. 7-12, 15-20)
* ``mb-tsmc``     model-based terminal sliding mode (eqs. 9, 17, d_hat = 0)
* ``linear-smc``  model-based sliding mode on a linear surface s = e_dot + lambda e
* ``ntsm``        model-based non-singular terminal sliding mode, s = e + (1/beta) sig(e_dot)^(p/q)
                  (Feng, Yu, Man, Automatica 38 (2002) 2159-2167), the loops' c1, c2 and switching
* ``px4-cascade`` PX4's position P / velocity PID / attitude P / rate PID with PX4's defaults
"""

from __future__ import annotations

from .attitude import AttitudeTsmc, CommandFilter
from .position import PositionTsmc, thrust_vector_to_attitude, attitude_to_thrust_vector
from .px4_cascade import Px4AttitudeRateControl, Px4PositionControl
from .px4_inner import Px4InnerLoop
from .rbf import RbfNetwork
from .types import AttitudeMeas, AttitudeThrustCmd, LawDiag, PositionMeas, RefSample

CONTROLLERS = ("ann-tsmc", "mb-tsmc", "linear-smc", "ntsm", "px4-cascade")
_VARIANT = {"ann-tsmc": "ann", "mb-tsmc": "mb", "linear-smc": "linear", "ntsm": "ntsm"}


def _check(controller: str) -> None:
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r} (choose from {', '.join(CONTROLLERS)})")


def build_position_law(controller: str, position_cfg, vehicle_cfg, baselines_cfg):
    """The position law of ``controller`` for what the controller believes (``vehicle``)."""
    _check(controller)
    if controller == "px4-cascade":
        return Px4PositionControl(baselines_cfg.px4_cascade, vehicle_cfg)
    return PositionTsmc(position_cfg, vehicle_cfg, _VARIANT[controller], baselines_cfg.linear_smc_lambda_position,
                        (baselines_cfg.ntsm_beta_position, baselines_cfg.ntsm_p_over_q))


def build_attitude_law(controller: str, attitude_cfg, airframe_cfg, baselines_cfg):
    """The onboard attitude law; ``airframe_cfg`` is the nominal airframe it believes."""
    _check(controller)
    if getattr(attitude_cfg, "law", "tsmc") == "px4":
        # PX4's own inner loop with SIH's motors (attitude_controller.law: px4): the law gives
        # the rotors' wrench (Px4InnerLoop.gives_wrench), whatever the position controller
        return Px4InnerLoop(attitude_cfg.px4, airframe_cfg, attitude_cfg.rate_hz)
    if controller == "px4-cascade":
        return Px4AttitudeRateControl(baselines_cfg.px4_cascade, airframe_cfg)
    return AttitudeTsmc(attitude_cfg, airframe_cfg, _VARIANT[controller], baselines_cfg.linear_smc_lambda_attitude,
                        (baselines_cfg.ntsm_beta_attitude, baselines_cfg.ntsm_p_over_q),
                        baselines_cfg.attitude_reference_accel_feedforward)


__all__ = ["CONTROLLERS", "build_position_law", "build_attitude_law", "AttitudeTsmc",
           "CommandFilter", "PositionTsmc", "Px4AttitudeRateControl", "Px4InnerLoop", "Px4PositionControl",
           "RbfNetwork", "AttitudeMeas", "AttitudeThrustCmd", "LawDiag", "PositionMeas",
           "RefSample", "thrust_vector_to_attitude", "attitude_to_thrust_vector"]
