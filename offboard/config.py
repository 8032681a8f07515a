"""Configuration: one YAML file, frozen dataclasses, validated at load.

The same file serves three programs, each reading its own sections:

* the daemon (``offboard run``): ``vehicle``, ``position_controller``, ``scenario.trajectory``,
  ``safety``, ``daemon``;
* the SITL (``plant-sitl``): ``plant``, ``attitude_controller``, ``scenario.disturbance``,
  ``sim``, ``sitl``;
* the in-process simulator (``offboard sim``): all of the flight sections.

``vehicle`` is what the controller *believes*; ``plant`` is the simulated *truth* (with
``mass_scale`` / ``inertia_scale`` / ``drag_scale`` multipliers for robustness studies).
Frames: the control laws work in the paper's frame, ENU world / FLU body (see ``frames.py``).
Units are in the key names.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import yaml

from .schema import ConfigError, build, param, set_dotted, to_dict

Vec3 = tuple[float, float, float]

__all__ = ["Config", "ConfigError", "load_config", "config_from_dict", "default_config_path",
           "parse_set_overrides", "dump_config"]


# --------------------------------------------------------------------------------------------
# Physical model (used twice: vehicle = belief, plant = truth)

@dataclass(frozen=True)
class ThrustModelConfig:
    """How normalised thrust (0..1, MAVLink SET_ATTITUDE_TARGET.thrust) maps to Newtons.

    ``hover``: thrust_n = thrust_norm / hover_thrust_norm * mass * g (linear through hover, as
    PX4's MPC_THR_HOVER assumes). ``rotor_max``: thrust_n = thrust_norm * 4 * rotor_thrust_max_n.
    """
    kind: str = param("hover", choices=("hover", "rotor_max"))
    hover_thrust_norm: float = param(0.5, gt=0.0, lt=1.0, doc="normalised thrust that hovers")


@dataclass(frozen=True)
class AirframeConfig:
    """Table 1 of the paper (defaults)."""
    mass_kg: float = param(0.74, unit="kg", gt=0.0, le=100.0)
    inertia_kg_m2: Vec3 = param((4.0e-3, 4.0e-3, 8.4e-3), unit="kg m^2", gt=0.0, le=10.0)
    rotor_inertia_kg_m2: float = param(2.8385e-5, unit="kg m^2", ge=0.0, le=1.0)
    arm_length_m: float = param(0.2, unit="m", gt=0.0, le=5.0)
    drag_lin_n_s_m: Vec3 = param((5.567e-4,) * 3, unit="N s/m", ge=0.0, le=100.0,
                                 doc="k_x, k_y, k_z")
    drag_ang_n_s_rad: Vec3 = param((5.567e-4,) * 3, unit="N m s^2/rad^2", ge=0.0, le=100.0,
                                   doc="k_phi, k_theta, k_psi (quadratic, ERRATA 5)")
    thrust_coeff: float = param(1.0, gt=0.0, doc="k_T of eq. 2")
    torque_coeff: float = param(1.0, gt=0.0, doc="k_tau of eq. 2")
    gravity_m_s2: float = param(9.81, unit="m/s^2", gt=0.0, le=30.0)
    rotor_thrust_max_n: float | None = param(None, unit="N", gt=0.0,
                                             doc="per-rotor thrust limit; null = unlimited (paper)")
    rotor_thrust_min_n: float | None = param(0.0, unit="N", ge=0.0,
                                             doc="per-rotor lower limit; null = none (paper)")
    thrust_model: ThrustModelConfig = param(default_factory=ThrustModelConfig)

    def _check(self) -> None:
        if self.rotor_thrust_max_n is not None:
            if self.rotor_thrust_min_n is not None and self.rotor_thrust_min_n >= self.rotor_thrust_max_n:
                raise ConfigError("rotor_thrust_min_n",
                                  f"must be < rotor_thrust_max_n = {self.rotor_thrust_max_n} N")
            if 4.0 * self.rotor_thrust_max_n * 0.999 <= self.mass_kg * self.gravity_m_s2:
                raise ConfigError("rotor_thrust_max_n",
                                  f"4 x {self.rotor_thrust_max_n} N cannot lift "
                                  f"{self.mass_kg} kg (needs > {self.mass_kg * self.gravity_m_s2 / 4:.4g} N)")
        elif self.thrust_model.kind == "rotor_max":
            raise ConfigError("thrust_model.kind",
                              "'rotor_max' needs rotor_thrust_max_n to be set")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def thrust_max_n(self) -> float:
        return math.inf if self.rotor_thrust_max_n is None else 4.0 * self.rotor_thrust_max_n


@dataclass(frozen=True)
class VehicleConfig(AirframeConfig):
    """What the controller believes about the vehicle (the daemon reads this)."""


@dataclass(frozen=True)
class PlantConfig(AirframeConfig):
    """The simulated truth (the SITL reads this). Scales multiply the values above."""
    mass_scale: float = param(1.0, gt=0.0, le=10.0)
    inertia_scale: float = param(1.0, gt=0.0, le=10.0)
    drag_scale: float = param(1.0, ge=0.0, le=100.0)

    @property
    def true_mass_kg(self) -> float:
        return self.mass_kg * self.mass_scale

    @property
    def true_inertia_kg_m2(self) -> Vec3:
        s = self.inertia_scale
        return tuple(j * s for j in self.inertia_kg_m2)  # type: ignore[return-value]


# --------------------------------------------------------------------------------------------
# Control laws

@dataclass(frozen=True)
class RbfConfig:
    """The RBF network of eqs. 10/18 and its adaptive law (eqs. 12/20, sign per ERRATA 8).

    phi_j(z) = exp(-|z_n - c_j 1|^2 / (2 width^2)), z_n = z / input_scale (ERRATA 1).
    input ``full`` is the paper's z = [x, x_dot, x_d, x_d_dot, x_d_ddot] (15 values);
    ``errors`` is [e, e_dot] (6 values).
    W_dot = gamma (phi s^T - leakage W - e_modification |s| W), then W is projected onto
    |W|_F <= weight_bound.
    """
    nodes: int = param(5, ge=1, le=64)
    width: float = param(0.4, gt=0.0, le=1e3)
    centre_range: tuple[float, float] = param((-2.0, 2.0))
    input: str = param("full", choices=("full", "errors"))
    input_scale: tuple[float, ...] | None = param(
        None, doc="divisor per input component (length 15/6) or per group of 3 (length 5/2); "
                  "null = the paper's raw inputs")
    gamma: float = param(1.0, ge=0.0, le=1e6, doc="adaptation gain; 0 freezes the weights")
    leakage: float = param(0.0, ge=0.0, le=1e3, doc="sigma-modification: - gamma sigma W")
    e_modification: float = param(0.0, ge=0.0, le=1e3,
                                  doc="e-modification: - gamma sigma_e |s| W (forgets during "
                                      "large transients, not near the sliding manifold)")
    weight_bound: float | None = param(None, gt=0.0, doc="projection bound on |W|_F; null = none")
    freeze_when_saturated: bool = param(False, doc="conditional-integration anti-windup: no "
                                                   "adaptation while an output limit is active")

    @property
    def input_dim(self) -> int:
        return 15 if self.input == "full" else 6

    def _check(self) -> None:
        lo, hi = self.centre_range
        if not lo <= hi:
            raise ConfigError("centre_range", f"must be [low, high] with low <= high (got {list(self.centre_range)})")
        if self.nodes > 1 and lo == hi:
            raise ConfigError("centre_range", "needs low < high for more than one node")
        if self.input_scale is not None:
            n = self.input_dim
            if len(self.input_scale) not in (n, n // 3):
                raise ConfigError("input_scale",
                                  f"must have {n} elements (one per input) or {n // 3} (one per "
                                  f"group of 3) for input '{self.input}' (got {len(self.input_scale)})")
            for i, v in enumerate(self.input_scale):
                if not (v > 0.0 and math.isfinite(v)):
                    raise ConfigError(f"input_scale[{i}]", f"must be > 0 and finite (got {v!r})")

    def expanded_scale(self) -> tuple[float, ...]:
        n = self.input_dim
        if self.input_scale is None:
            return (1.0,) * n
        if len(self.input_scale) == n:
            return tuple(self.input_scale)
        return tuple(v for v in self.input_scale for _ in range(3))

    def centres(self) -> tuple[float, ...]:
        lo, hi = self.centre_range
        if self.nodes == 1:
            return ((lo + hi) / 2.0,)
        return tuple(lo + (hi - lo) * j / (self.nodes - 1) for j in range(self.nodes))


@dataclass(frozen=True)
class TsmcGainsConfig:
    """Terminal sliding surface s = e_dot + alpha |e|^beta sign(e) and reaching law gains."""
    alpha: Vec3 = param((1.1,) * 3, gt=0.0, le=1e4)
    beta: Vec3 = param((0.5,) * 3, gt=0.0, lt=1.0)
    c1: Vec3 = param((15.0,) * 3, gt=0.0, le=1e5)
    c2: Vec3 = param((0.5,) * 3, ge=0.0, le=1e5)
    switching: str = param("sign", choices=("sign", "sat", "tanh"))
    eps: float = param(0.05, gt=0.0, le=100.0, doc="boundary-layer width of sat/tanh")
    e_min: float = param(1e-3, gt=0.0, le=1.0, doc="floor on |e| in |e|^(beta-1) (ERRATA 3)")
    literal_signs: bool = param(False, doc="take eqs. 12/20 with the printed sign (ERRATA 8)")


@dataclass(frozen=True)
class PositionControllerConfig(TsmcGainsConfig):
    """Position ANN-TSMC (eqs. 7-12) with the eq. 6 attitude extraction."""
    rate_hz: float = param(1000.0, unit="Hz", gt=0.0, le=10000.0)
    rbf: RbfConfig = param(default_factory=RbfConfig)
    tilt_max_rad: float | None = param(None, unit="rad", gt=0.0, lt=math.pi / 2)
    thrust_min_n: float = param(0.0, unit="N", ge=0.0)
    thrust_max_n: float | None = param(None, unit="N", gt=0.0,
                                       doc="null = the vehicle's 4 x rotor_thrust_max_n")
    thrust_xy_margin_n: float = param(0.0, unit="N", ge=0.0,
                                      doc="horizontal thrust kept when the vertical saturates "
                                          "(PX4's MPC_THR_XY_MARG, in Newtons)")
    feedforward: bool = param(False, doc="ann: add the reference's model force m a_d + k v_d "
                                         "(k: vehicle.drag_lin_n_s_m) to the thrust vector, "
                                         "so the network learns only what the model lacks; "
                                         "false: the paper's law (mb and linear have it)")


def _sih(name):
    from .control.px4_inner import SIH_QUADX_DEFAULTS
    return SIH_QUADX_DEFAULTS[name]


@dataclass(frozen=True)
class Px4InnerConfig:
    """PX4's multicopter inner loop (``attitude_controller.law: px4``; offboard/control/
    px4_inner.py, facts in docs/px4-sih-model.md) under PX4's names, at the SIH quadrotor's
    defaults (airframe 10040_sihsim_quadx). The SITL serves and accepts them as PX4
    parameters. The vehicle's thrust and torque maxima and arm come from ``plant``."""
    MC_ROLL_P: float = param(_sih("MC_ROLL_P"), ge=0.0, le=12.0)
    MC_PITCH_P: float = param(_sih("MC_PITCH_P"), ge=0.0, le=12.0)
    MC_YAW_P: float = param(_sih("MC_YAW_P"), ge=0.0, le=5.0)
    MC_YAW_WEIGHT: float = param(_sih("MC_YAW_WEIGHT"), ge=0.0, le=1.0)
    MC_ROLLRATE_MAX: float = param(_sih("MC_ROLLRATE_MAX"), unit="deg/s", gt=0.0, le=1800.0)
    MC_PITCHRATE_MAX: float = param(_sih("MC_PITCHRATE_MAX"), unit="deg/s", gt=0.0, le=1800.0)
    MC_YAWRATE_MAX: float = param(_sih("MC_YAWRATE_MAX"), unit="deg/s", gt=0.0, le=1800.0)
    MC_ROLLRATE_P: float = param(_sih("MC_ROLLRATE_P"), ge=0.0, le=0.6)
    MC_ROLLRATE_I: float = param(_sih("MC_ROLLRATE_I"), ge=0.0)
    MC_ROLLRATE_D: float = param(_sih("MC_ROLLRATE_D"), ge=0.0, le=0.01)
    MC_ROLLRATE_FF: float = param(_sih("MC_ROLLRATE_FF"), ge=0.0)
    MC_ROLLRATE_K: float = param(_sih("MC_ROLLRATE_K"), ge=0.01, le=5.0)
    MC_PITCHRATE_P: float = param(_sih("MC_PITCHRATE_P"), ge=0.0, le=0.6)
    MC_PITCHRATE_I: float = param(_sih("MC_PITCHRATE_I"), ge=0.0)
    MC_PITCHRATE_D: float = param(_sih("MC_PITCHRATE_D"), ge=0.0)
    MC_PITCHRATE_FF: float = param(_sih("MC_PITCHRATE_FF"), ge=0.0)
    MC_PITCHRATE_K: float = param(_sih("MC_PITCHRATE_K"), ge=0.01, le=5.0)
    MC_YAWRATE_P: float = param(_sih("MC_YAWRATE_P"), ge=0.0, le=0.6)
    MC_YAWRATE_I: float = param(_sih("MC_YAWRATE_I"), ge=0.0)
    MC_YAWRATE_D: float = param(_sih("MC_YAWRATE_D"), ge=0.0)
    MC_YAWRATE_FF: float = param(_sih("MC_YAWRATE_FF"), ge=0.0)
    MC_YAWRATE_K: float = param(_sih("MC_YAWRATE_K"), ge=0.01, le=5.0)
    MC_RR_INT_LIM: float = param(_sih("MC_RR_INT_LIM"), ge=0.0)
    MC_PR_INT_LIM: float = param(_sih("MC_PR_INT_LIM"), ge=0.0)
    MC_YR_INT_LIM: float = param(_sih("MC_YR_INT_LIM"), ge=0.0)
    MC_YAW_TQ_CUTOFF: float = param(_sih("MC_YAW_TQ_CUTOFF"), unit="Hz", ge=0.0, le=10.0)
    IMU_GYRO_CUTOFF: float = param(_sih("IMU_GYRO_CUTOFF"), unit="Hz", ge=0.0, le=1000.0)
    IMU_DGYRO_CUTOFF: float = param(_sih("IMU_DGYRO_CUTOFF"), unit="Hz", ge=0.0, le=1000.0)
    SIH_T_TAU: float = param(_sih("SIH_T_TAU"), unit="s", ge=0.0, le=1.0,
                             doc="SIH's first-order motor time constant (the vehicle's motors)")


@dataclass(frozen=True)
class AttitudeControllerConfig(TsmcGainsConfig):
    """Attitude ANN-TSMC (eqs. 15-20) with a command filter for the reference derivatives;
    or, with ``law: px4``, PX4's own inner loop (``px4``) as the SITL's autopilot."""
    law: str = param("tsmc", choices=("tsmc", "px4"),
                     doc="tsmc: the controller's sliding-mode attitude law (default, the "
                         "paper's); px4: PX4's attitude P + rate PID + allocation + SIH motors, "
                         "run at rate_hz (PX4 SIH: 250)")
    px4: Px4InnerConfig = param(default_factory=Px4InnerConfig)
    rate_hz: float = param(1000.0, unit="Hz", gt=0.0, le=10000.0)
    rbf: RbfConfig = param(default_factory=lambda: RbfConfig(nodes=7, centre_range=(-3.0, 3.0)))
    command_filter_rad_s: float = param(200.0, unit="rad/s", gt=0.0, le=1e4,
                                        doc="natural frequency of the critically damped "
                                            "filter giving xi_d_dot, xi_d_ddot (ERRATA 4)")
    torque_max_nm: Vec3 | None = param(None, unit="N m", gt=0.0, doc="null = unlimited")


@dataclass(frozen=True)
class Px4CascadeConfig:
    """PX4's multicopter cascade, with PX4's default parameters under PX4's names.

    Rate-loop outputs are PX4's normalised torques; they are scaled to this vehicle by its
    maximum torque per axis (arm x per-rotor thrust for roll/pitch, k_tau/k_T x per-rotor
    thrust x 2 for yaw), as PX4's control allocation would.
    """
    MPC_XY_P: float = param(0.95, ge=0.0)
    MPC_Z_P: float = param(1.0, ge=0.0)
    MPC_XY_VEL_P_ACC: float = param(1.8, ge=0.0)
    MPC_XY_VEL_I_ACC: float = param(0.4, ge=0.0)
    MPC_XY_VEL_D_ACC: float = param(0.2, ge=0.0)
    MPC_Z_VEL_P_ACC: float = param(4.0, ge=0.0)
    MPC_Z_VEL_I_ACC: float = param(2.0, ge=0.0)
    MPC_Z_VEL_D_ACC: float = param(0.0, ge=0.0)
    MPC_XY_VEL_MAX: float = param(12.0, unit="m/s", gt=0.0)
    MPC_Z_VEL_MAX_UP: float = param(3.0, unit="m/s", gt=0.0)
    MPC_Z_VEL_MAX_DN: float = param(1.5, unit="m/s", gt=0.0)
    MPC_TILTMAX_AIR: float = param(45.0, unit="deg", gt=0.0, lt=90.0)
    MPC_THR_MIN: float = param(0.12, ge=0.0, lt=1.0)
    MPC_THR_MAX: float = param(1.0, gt=0.0, le=1.0)
    MPC_THR_XY_MARG: float = param(0.3, ge=0.0, le=1.0)
    MC_ROLL_P: float = param(6.5, ge=0.0)
    MC_PITCH_P: float = param(6.5, ge=0.0)
    MC_YAW_P: float = param(2.8, ge=0.0)
    MC_ROLLRATE_P: float = param(0.15, ge=0.0)
    MC_ROLLRATE_I: float = param(0.2, ge=0.0)
    MC_ROLLRATE_D: float = param(0.003, ge=0.0)
    MC_PITCHRATE_P: float = param(0.15, ge=0.0)
    MC_PITCHRATE_I: float = param(0.2, ge=0.0)
    MC_PITCHRATE_D: float = param(0.003, ge=0.0)
    MC_YAWRATE_P: float = param(0.2, ge=0.0)
    MC_YAWRATE_I: float = param(0.1, ge=0.0)
    MC_YAWRATE_D: float = param(0.0, ge=0.0)
    MC_RR_INT_LIM: float = param(0.3, ge=0.0)
    MC_PR_INT_LIM: float = param(0.3, ge=0.0)
    MC_YR_INT_LIM: float = param(0.3, ge=0.0)
    MC_ROLLRATE_MAX: float = param(220.0, unit="deg/s", gt=0.0)
    MC_PITCHRATE_MAX: float = param(220.0, unit="deg/s", gt=0.0)
    MC_YAWRATE_MAX: float = param(200.0, unit="deg/s", gt=0.0)


@dataclass(frozen=True)
class BaselinesConfig:
    linear_smc_lambda_position: Vec3 = param((2.0,) * 3, unit="1/s", gt=0.0,
                                             doc="slope of the linear surface s = e_dot + lambda e")
    linear_smc_lambda_attitude: Vec3 = param((15.0,) * 3, unit="1/s", gt=0.0)
    ntsm_beta_position: Vec3 = param((1.7,) * 3, gt=0.0, le=1e4,
                                     doc="ntsm: s = e + (1/beta) sig(e_dot)^(p/q) (Feng, Yu, Man 2002)")
    ntsm_beta_attitude: Vec3 = param((1.7,) * 3, gt=0.0, le=1e4)
    ntsm_p_over_q: float = param(5.0 / 3.0, gt=1.0, lt=2.0, doc="ntsm: the exponent p/q of e_dot")
    attitude_reference_accel_feedforward: bool = param(
        True, doc="the model-based baselines (mb-tsmc, linear-smc, ntsm) feed the command "
                  "filter's xi_d_ddot forward (eq. 17); ann-tsmc has no such term")
    px4_cascade: Px4CascadeConfig = param(default_factory=Px4CascadeConfig)


# --------------------------------------------------------------------------------------------
# Scenario

@dataclass(frozen=True)
class HoverTrajConfig:
    position_m: Vec3 = param((0.0, 0.0, 2.0), unit="m")


@dataclass(frozen=True)
class StepTrajConfig:
    start_m: Vec3 = param((0.0, 0.0, 2.0), unit="m")
    end_m: Vec3 = param((1.0, 0.0, 2.0), unit="m")
    step_time_s: float = param(1.0, unit="s", ge=0.0)


@dataclass(frozen=True)
class Figure8TrajConfig:
    centre_m: Vec3 = param((0.0, 0.0, 2.0), unit="m")
    amplitude_m: tuple[float, float] = param((2.0, 1.0), unit="m", doc="x and y half-widths")
    period_s: float = param(12.0, unit="s", gt=0.0)


@dataclass(frozen=True)
class WaypointsTrajConfig:
    points_m: tuple[Vec3, ...] = param(((0.0, 0.0, 2.0), (2.0, 0.0, 2.0), (2.0, 2.0, 3.0),
                                        (0.0, 2.0, 2.0), (0.0, 0.0, 2.0)), unit="m")
    segment_time_s: float = param(4.0, unit="s", gt=0.0)

    def _check(self) -> None:
        if len(self.points_m) < 2:
            raise ConfigError("points_m", "needs at least 2 points")


@dataclass(frozen=True)
class TrajectoryConfig:
    """Reference trajectory, ENU, with analytic derivatives. ``paper`` is the helix of §3."""
    name: str = param("paper", choices=("paper", "hover", "step", "figure8", "waypoints"))
    yaw_rad: float = param(0.0, unit="rad", ge=-math.pi, le=math.pi,
                           doc="psi_d, paper frame (0 = nose east)")
    hover: HoverTrajConfig = param(default_factory=HoverTrajConfig)
    step: StepTrajConfig = param(default_factory=StepTrajConfig)
    figure8: Figure8TrajConfig = param(default_factory=Figure8TrajConfig)
    waypoints: WaypointsTrajConfig = param(default_factory=WaypointsTrajConfig)


@dataclass(frozen=True)
class InitialStateConfig:
    pos_m: Vec3 = param((0.5, 0.5, 0.5), unit="m")
    vel_m_s: Vec3 = param((0.0, 0.0, 0.0), unit="m/s")
    euler_rad: Vec3 = param((0.0, 0.0, 0.0), unit="rad")
    euler_rate_rad_s: Vec3 = param((0.0, 0.0, 0.0), unit="rad/s")


@dataclass(frozen=True)
class SinusoidDisturbanceConfig:
    """The paper's d_xyz = a sin(w t), d_att = b sin(w' t) (accelerations)."""
    pos_amp_m_s2: Vec3 = param((0.1,) * 3, unit="m/s^2")
    pos_freq_rad_s: float = param(1.0, unit="rad/s", ge=0.0)
    att_amp_rad_s2: Vec3 = param((0.1,) * 3, unit="rad/s^2")
    att_freq_rad_s: float = param(0.5, unit="rad/s", ge=0.0)


@dataclass(frozen=True)
class GustConfig:
    """First-order Gauss-Markov gusts (accelerations), reproducible from ``seed``."""
    std_m_s2: Vec3 = param((0.3,) * 3, unit="m/s^2", ge=0.0)
    tau_s: float = param(0.5, unit="s", gt=0.0)
    seed: int = param(0, ge=0)


@dataclass(frozen=True)
class DisturbanceConfig:
    """Sum of the enabled models, all multiplied by ``scale``."""
    scale: float = param(1.0, ge=0.0, le=1e3)
    sinusoid: SinusoidDisturbanceConfig | None = param(default_factory=SinusoidDisturbanceConfig)
    wind_m_s2: Vec3 = param((0.0, 0.0, 0.0), unit="m/s^2", doc="constant wind as acceleration")
    gusts: GustConfig | None = param(None)


@dataclass(frozen=True)
class ScenarioConfig:
    trajectory: TrajectoryConfig = param(default_factory=TrajectoryConfig)
    initial: InitialStateConfig = param(default_factory=InitialStateConfig)
    duration_s: float = param(20.0, unit="s", gt=0.0, le=86400.0)
    metrics_start_s: float = param(2.0, unit="s", ge=0.0)
    disturbance: DisturbanceConfig = param(default_factory=DisturbanceConfig)

    def _check(self) -> None:
        if self.metrics_start_s >= self.duration_s:
            raise ConfigError("metrics_start_s", f"must be < duration_s = {self.duration_s} s")


@dataclass(frozen=True)
class SimConfig:
    plant_rate_hz: float = param(1000.0, unit="Hz", gt=0.0, le=100000.0)
    link_delay_s: float = param(0.0, unit="s", ge=0.0, le=1.0,
                                doc="transport delay of the position loop's output")
    telemetry_delay_s: float = param(0.0, unit="s", ge=0.0, le=1.0,
                                     doc="age of the state the position loop sees")


# --------------------------------------------------------------------------------------------
# Programs around the laws. Each section belongs to one program; the SITL never reads the
# daemon's sections and vice versa.

@dataclass(frozen=True)
class SitlHomeConfig:
    """Where the SITL's local NED origin (and home) sits on the globe (GLOBAL_POSITION_INT)."""
    lat_deg: float = param(47.397742, unit="deg", ge=-90.0, le=90.0, doc="PX4 SITL's default")
    lon_deg: float = param(8.545594, unit="deg", ge=-180.0, le=180.0)
    alt_m: float = param(488.0, unit="m", ge=-500.0, le=10000.0, doc="AMSL")


@dataclass(frozen=True)
class SitlPx4ParamsConfig:
    """PX4 parameters the SITL implements, under PX4's names, with PX4's defaults. Also
    readable and settable over the parameter protocol."""
    COM_OF_LOSS_T: float = param(1.0, unit="s", ge=0.0, le=60.0,
                                 doc="offboard signal timeout before the failsafe")
    COM_OBL_RC_ACT: int = param(0, ge=0, le=7, doc="offboard-loss action with RC (0 Position: "
                                "without RC, as in SITL, PX4 takes sitl.offboard_loss_action)")
    COM_DISARM_LAND: float = param(2.0, unit="s", le=20.0, doc="auto-disarm after landing; <= 0 off")
    COM_DISARM_PRFLT: float = param(10.0, unit="s", le=60.0,
                                    doc="auto-disarm when no take-off follows arming; <= 0 off")
    MPC_THR_HOVER: float = param(0.5, ge=0.1, le=0.8, doc="hover thrust the position loop assumes")
    MPC_Z_V_AUTO_DN: float = param(1.5, unit="m/s", gt=0.0, le=8.0, doc="descent speed (auto)")
    MPC_Z_V_AUTO_UP: float = param(3.0, unit="m/s", gt=0.0, le=8.0, doc="climb speed (auto)")
    MPC_TKO_SPEED: float = param(1.5, unit="m/s", gt=0.0, le=5.0, doc="take-off climb speed")
    MPC_LAND_SPEED: float = param(0.7, unit="m/s", gt=0.0, le=4.0, doc="final landing speed")
    MPC_LAND_ALT1: float = param(10.0, unit="m", ge=0.0, le=122.0,
                                 doc="below this height the descent slows down")
    MPC_LAND_ALT2: float = param(5.0, unit="m", ge=0.0, le=122.0,
                                 doc="below this height the descent is MPC_LAND_SPEED")
    MPC_XY_CRUISE: float = param(5.0, unit="m/s", gt=0.0, le=20.0, doc="horizontal speed (auto)")
    MIS_TAKEOFF_ALT: float = param(2.5, unit="m", ge=0.0, le=100.0, doc="take-off height")
    RTL_RETURN_ALT: float = param(60.0, unit="m", ge=0.0, le=1000.0)
    RTL_CONE_ANG: float = param(45.0, unit="deg", ge=0.0, le=90.0,
                                doc="return height is min(RTL_RETURN_ALT, distance tan(angle))")
    LNDMC_TRIG_TIME: float = param(1.0, unit="s", gt=0.0, le=10.0,
                                   doc="ground contact this long = landed")

    def _check(self) -> None:
        if self.MPC_LAND_ALT2 > self.MPC_LAND_ALT1:
            raise ConfigError("MPC_LAND_ALT2", f"must be <= MPC_LAND_ALT1 = {self.MPC_LAND_ALT1} m")


@dataclass(frozen=True)
class SitlNoiseConfig:
    """Seeded sensor-noise and latency model on what the SITL reports (never on the truth it
    flies). Standard deviations of white noise; ``delay_s`` delays every reported sample; the
    ``*_drift_*`` keys add an estimator's slow drifts (plant_sitl/noise.py GaussMarkov; EKF2's
    in configs/px4-sih.yaml, fitted by scripts/px4_estimator_fit.py), in flight only."""
    enabled: bool = param(False)
    seed: int = param(0, ge=0)
    pos_std_m: Vec3 = param((0.02, 0.02, 0.03), unit="m", ge=0.0, le=10.0, doc="NED")
    vel_std_m_s: Vec3 = param((0.03, 0.03, 0.04), unit="m/s", ge=0.0, le=10.0, doc="NED")
    att_std_rad: float = param(0.003, unit="rad", ge=0.0, le=1.0, doc="per axis")
    rate_std_rad_s: float = param(0.01, unit="rad/s", ge=0.0, le=10.0, doc="gyro, per axis")
    acc_std_m_s2: float = param(0.05, unit="m/s^2", ge=0.0, le=10.0, doc="accelerometer, per axis")
    delay_s: float = param(0.0, unit="s", ge=0.0, le=0.5, doc="reporting delay of every sample")
    # An estimator's slowly varying errors (EKF2 against SIH's truth, docs/px4-sih-model.md):
    # each a first-order Gauss-Markov process per axis, stationary std and correlation time,
    # advanced exactly over the steps between two reported samples; 0 std = off.
    pos_drift_std_m: Vec3 = param((0.0, 0.0, 0.0), unit="m", ge=0.0, le=10.0,
                                  doc="NED position drift, stationary std")
    pos_drift_tau_s: Vec3 = param((5.0, 5.0, 5.0), unit="s", gt=0.0, le=3600.0,
                                  doc="NED position drift, correlation time")
    pos_drift_smooth_s: Vec3 = param((0.0, 0.0, 0.0), unit="s", ge=0.0, le=600.0,
                                     doc="NED position drift, first-order smoothing time "
                                         "constant (0 = a first-order process)")
    att_bias_std_rad: Vec3 = param((0.0, 0.0, 0.0), unit="rad", ge=0.0, le=1.0,
                                   doc="attitude estimate's slow bias, body roll/pitch/yaw, "
                                       "stationary std; PX4's inner loop holds the biased "
                                       "estimate on the target, so the true attitude is off")
    att_bias_tau_s: Vec3 = param((5.0, 5.0, 5.0), unit="s", gt=0.0, le=3600.0,
                                 doc="attitude bias, correlation time")
    vel_drift_pos_gain_per_s: Vec3 = param((0.0, 0.0, 0.0), unit="1/s", ge=-10.0, le=10.0,
                                           doc="NED velocity error per metre of position drift "
                                               "(EKF2 reports both wrong together)")
    vel_drift_std_m_s: Vec3 = param((0.0, 0.0, 0.0), unit="m/s", ge=0.0, le=10.0,
                                    doc="NED velocity drift beside that (independent of the "
                                        "position's), stationary std")
    vel_drift_tau_s: Vec3 = param((5.0, 5.0, 5.0), unit="s", gt=0.0, le=3600.0,
                                  doc="NED velocity drift, correlation time")


@dataclass(frozen=True)
class SitlConfig:
    """plant-sitl: identity, ports and PX4 behaviour of the bundled SITL.

    Defaults are PX4 SITL instance 0. ``plant-sitl --instance N`` adds N to the offboard
    link's two ports and to the GCS link's local port and makes the system id N + 1.
    """
    bind_host: str = param("127.0.0.1", doc="address the SITL's UDP links bind to")
    remote_host: str = param("127.0.0.1", doc="where it sends before a peer is heard")
    offboard_local_port: int = param(14580, ge=1, le=65535, doc="onboard/API link, local")
    offboard_remote_port: int = param(14540, ge=1, le=65535, doc="onboard/API link, remote")
    gcs_local_port: int = param(18570, ge=1, le=65535, doc="GCS link, local")
    gcs_remote_port: int = param(14550, ge=1, le=65535, doc="GCS link, remote")
    sysid: int = param(1, ge=1, le=255, doc="MAV_SYS_ID")
    compid: int = param(1, ge=1, le=255, doc="MAV_COMP_ID (MAVSDK needs 1 for an autopilot)")
    initial_heading_ned_deg: float = param(0.0, unit="deg", ge=-180.0, le=360.0,
                                           doc="heading it boots with, on the ground at home")
    arming_refused_after_boot_s: float = param(4.0, unit="s", ge=0.0, le=600.0,
                                               doc="arming refused this long after boot, as "
                                                   "PX4's estimator settles")
    offboard_loss_action: str = param("rtl", choices=("rtl", "land", "hold", "disarm"),
                                      doc="what the offboard-loss failsafe does without RC "
                                          "(PX4 main in SITL: Return)")
    offboard_loss_delay_s: float = param(0.03, unit="s", ge=0.0, le=0.6,
                                         doc="failsafe fires COM_OF_LOSS_T + this after the last "
                                             "valid setpoint (genuine PX4 main: its failsafe EVENT "
                                             "is stamped + 0.037 s; the next 1 Hz heartbeat shows "
                                             "it up to 1 s later)")
    mode_after_boot: str = param("hold", choices=("hold", "offboard"),
                                 doc="boot mode (PX4 SITL without RC reports Hold)")
    physics_backend: str = param("auto", choices=("auto", "python", "jit"),
                                 doc="vehicle step: compiled (jit, needs numba) or pure Python; "
                                     "auto = jit when numba is installed")
    status_every_s: float = param(10.0, unit="s", ge=0.0, le=3600.0,
                                  doc="period of the counters log line (wall time); 0 = off")
    px4: SitlPx4ParamsConfig = param(default_factory=SitlPx4ParamsConfig)
    home: SitlHomeConfig = param(default_factory=SitlHomeConfig)
    noise: SitlNoiseConfig = param(default_factory=SitlNoiseConfig)

    def _check(self) -> None:
        if self.offboard_local_port == self.gcs_local_port:
            raise ConfigError("gcs_local_port", f"must differ from offboard_local_port = "
                                                f"{self.offboard_local_port}")


@dataclass(frozen=True)
class SafetyConfig:
    """offboard run: limits around the take-off point and what to do on a breach or a signal.

    Actions: ``land`` (MAV_CMD_NAV_LAND -> AUTO.LAND), ``hold`` (DO_SET_MODE AUTO.LOITER),
    ``rtl`` (MAV_CMD_NAV_RETURN_TO_LAUNCH). After the action the daemon stops streaming
    setpoints, waits for the disarm (land, rtl) or the mode change (hold) and exits non-zero.
    """
    max_altitude_m: float = param(30.0, unit="m", gt=0.0, doc="above the take-off point")
    geofence_radius_m: float = param(20.0, unit="m", gt=0.0, doc="horizontal, around take-off")
    breach_action: str = param("land", choices=("land", "hold", "rtl"),
                               doc="what a max-altitude or geofence breach does")
    signal_action: str = param("land", choices=("land", "hold", "rtl"),
                               doc="what SIGINT/SIGTERM in flight does")


@dataclass(frozen=True)
class DriftModelConfig:
    """daemon.estimator_model.drift: the reported position's drift, a Gauss-Markov process u
    (stationary std, correlation time) smoothed by a first-order lag (d' = (u - d) / smooth)."""
    std_m: Vec3 = param((0.178, 0.178, 0.099), unit="m", gt=0.0, le=10.0, doc="stationary std")
    tau_s: Vec3 = param((3.85, 3.85, 2.26), unit="s", gt=0.0, le=3600.0, doc="correlation time")
    smooth_s: Vec3 = param((1.0, 1.0, 0.86), unit="s", gt=0.0, le=600.0,
                           doc="smoothing time constant")


@dataclass(frozen=True)
class VelocityDriftModelConfig:
    """daemon.estimator_model.vel_drift: the reported velocity's own drift (beside the part
    tied to the position's drift), a first-order Gauss-Markov process."""
    std_m_s: Vec3 = param((0.108, 0.108, 0.061), unit="m/s", gt=0.0, le=10.0, doc="stationary std")
    tau_s: Vec3 = param((2.79, 2.79, 0.94), unit="s", gt=0.0, le=3600.0, doc="correlation time")


@dataclass(frozen=True)
class EstimatorModelConfig:
    """daemon.estimator_model: the autopilot's estimator as the daemon's drift Kalman filter
    models it (offboard/control/drift_kf.py), per axis of the daemon's frame (x east, y north,
    z up): reported position p + d + white, reported velocity v + g d + e + white. The defaults
    are PX4 EKF2 as measured on a genuine PX4 SIH against its ground truth
    (scripts/px4_estimator_fit.py, docs/px4-sih-model.md: N and E pooled, D its own; the
    velocity's white noise is the fit's 2 mm/s floor, the spectrum leaving none); the
    process noise (accel_psd_m2_s3, bias_psd_m2_s5) is the filter's tuning. enabled: the
    filter's unmodelled acceleration feeds the position observer and the predictor (with
    position_observer_rad_s 0 its velocity, the reported position's derivative, replaces the
    reported velocity as well)."""
    enabled: bool = param(False)
    pos_std_m: Vec3 = param((0.0058, 0.0058, 0.0006), unit="m", gt=0.0, le=10.0,
                            doc="white noise on the reported position")
    vel_std_m_s: Vec3 = param((0.002, 0.002, 0.002), unit="m/s", gt=0.0, le=10.0,
                              doc="white noise on the reported velocity")
    drift: DriftModelConfig = param(default_factory=DriftModelConfig)
    vel_drift_gain_per_s: Vec3 = param((1.21, 1.21, 0.82), unit="1/s", ge=-10.0, le=10.0,
                                       doc="g: the reported velocity's error per metre of drift")
    vel_drift: VelocityDriftModelConfig = param(default_factory=VelocityDriftModelConfig)
    accel_psd_m2_s3: Vec3 = param((0.05, 0.05, 0.05), unit="m^2/s^3", gt=0.0, le=1e4,
                                  doc="tuning: white acceleration the model misses, intensity")
    bias_psd_m2_s5: Vec3 = param((0.4, 0.4, 0.4), unit="m^2/s^5", ge=0.0, le=1e4,
                                 doc="tuning: the unmodelled acceleration's random walk, "
                                     "intensity (how fast it follows mass, drag, wind)")
    predictor_bias_gain: Vec3 = param((1.0, 1.0, 1.0), ge=0.0, le=1.0,
                                      doc="the share of the filter's unmodelled acceleration "
                                          "the predictor adds over its horizon (the position "
                                          "observer is fed all of it)")
    velocity_blend: float = param(0.0, ge=0.0, le=1.0,
                                  doc="with the position observer: the share of the filter's own "
                                      "velocity (the reported position's derivative as it "
                                      "estimates it) in the velocity the law and the predictor "
                                      "get, the rest the observer's")


@dataclass(frozen=True)
class DaemonConfig:
    """offboard run: connection, timeouts and flight phases of the companion daemon.

    The position loop steps once per new LOCAL_POSITION_NED sample (requested at
    ``position_controller.rate_hz``), dt from the vehicle's ``time_boot_ms`` clamped to
    [dt_min_s, dt_max_s]. Durations named ``*_vehicle_s`` run on the vehicle's clock
    (time_boot_ms); the other timeouts on the daemon's monotonic clock.
    """
    connect: str = param("udpin:127.0.0.1:14540", doc="pymavlink or MAVSDK connection URL")
    source_system: int = param(1, ge=1, le=255, doc="our MAVLink system id")
    source_component: int = param(191, ge=1, le=255, doc="our component id (191 = onboard computer)")
    target_system: int = param(0, ge=0, le=255, doc="autopilot system id; 0 = the first heard")
    heartbeat_timeout_s: float = param(15.0, unit="s", gt=0.0, le=3600.0,
                                       doc="wait this long for the autopilot's first heartbeat")
    link_lost_s: float = param(3.0, unit="s", gt=0.0, le=60.0,
                               doc="the autopilot's heartbeat missing this long = link lost; it is "
                                   "missing from when it was due (1 s after the last, PX4's "
                                   "rate), so the link is lost 1 s + this after the last one")
    reconnect_timeout_s: float = param(0.0, unit="s", ge=0.0, le=3600.0,
                                       doc="after a link loss wait this long for it to return "
                                           "(not commanding); 0 = exit at once")
    telemetry_timeout_s: float = param(10.0, unit="s", gt=0.0, le=600.0,
                                       doc="wait this long for fresh, finite telemetry")
    telemetry_ready_samples: int = param(10, ge=1, le=10000,
                                         doc="consecutive fresh position samples before going on")
    attitude_rate_hz: float = param(50.0, unit="Hz", gt=0.0, le=1000.0,
                                    doc="ATTITUDE_QUATERNION rate asked for (PX4's onboard "
                                        "default; the position law needs only the heading)")
    attitude_max_age_s: float = param(0.1, unit="s", gt=0.0, le=5.0,
                                      doc="attitude older than this (vehicle time) is stale")
    dt_min_s: float = param(0.002, unit="s", gt=0.0, le=1.0, doc="lower clamp of the loop's dt")
    dt_max_s: float = param(0.05, unit="s", gt=0.0, le=1.0,
                            doc="upper clamp of the loop's dt; a longer gap is a stale sample")
    stop_streams: tuple[int, ...] = param(
        (30, 33, 105, 331, 74, 83, 85, 141, 111, 1, 2, 4, 147, 242), ge=0, le=65535,
        doc="message ids the daemon does not use, switched off on its link with "
            "SET_MESSAGE_INTERVAL -1 (ATTITUDE, GLOBAL_POSITION_INT, HIGHRES_IMU, ODOMETRY, "
            "VFR_HUD, ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED, ALTITUDE, TIMESYNC requests, "
            "SYS_STATUS, SYSTEM_TIME, PING, BATTERY_STATUS, HOME_POSITION): less to decode and "
            "fewer wake-ups per loop period; [] leaves the vehicle's streams alone")
    prime_vehicle_s: float = param(1.0, unit="s", ge=0.0, le=60.0,
                                   doc="stream setpoints this long before asking for OFFBOARD")
    command_timeout_s: float = param(0.5, unit="s", gt=0.0, le=30.0, doc="first ACK wait")
    command_retries: int = param(3, ge=0, le=20, doc="retransmissions without an ACK")
    command_backoff: float = param(1.5, ge=1.0, le=10.0, doc="ACK wait multiplier per retry")
    mode_ack_window_s: float = param(0.3, unit="s", ge=0.0, le=5.0,
                                     doc="DO_SET_MODE verdict = last ACK this long after the first")
    confirm_timeout_s: float = param(3.0, unit="s", gt=0.0, le=60.0,
                                     doc="an accepted mode/arm must show in a heartbeat this soon")
    offboard_attempts: int = param(3, ge=1, le=20, doc="OFFBOARD requests before giving up")
    offboard_retry_s: float = param(1.0, unit="s", ge=0.0, le=60.0,
                                    doc="first wait before re-requesting a refused OFFBOARD (x2 each)")
    arm: bool = param(True, doc="arm the vehicle; false = wait for an operator to arm (--no-arm)")
    arm_timeout_s: float = param(30.0, unit="s", gt=0.0, le=600.0,
                                 doc="deadline for arming (retries while refused after boot)")
    arm_retry_s: float = param(1.0, unit="s", gt=0.0, le=60.0,
                               doc="wait between arming attempts (vehicle time; the daemon's "
                                   "clock when the telemetry stops)")
    operator_arm_timeout_s: float = param(300.0, unit="s", gt=0.0, le=86400.0,
                                          doc="with arm: false, wait this long for an operator")
    takeoff_vehicle_s: float = param(5.0, unit="s", gt=0.0, le=120.0,
                                     doc="smooth (quintic) climb from the take-off point to the "
                                         "trajectory's start, arriving with its velocity")
    ground_height_m: float = param(0.15, unit="m", ge=0.0, le=5.0,
                                   doc="below this height above take-off the vehicle is on the "
                                       "ground: adaptation frozen, law state reset")
    track_vehicle_s: float = param(20.0, unit="s", gt=0.0, le=86400.0,
                                   doc="how long the trajectory is tracked")
    metrics_start_s: float = param(2.0, unit="s", ge=0.0, doc="metrics window starts this long "
                                                              "into the tracking phase")
    tracking_bound_m: float = param(0.10, unit="m", gt=0.0, le=100.0,
                                    doc="a flight whose pos_rms_3d_m over the metrics window is "
                                        "above this missed its bound (verdict missed_bound; "
                                        "the exit code stays about safety)")
    descend_height_m: float | None = param(
        1.0, unit="m", ge=0.0, le=100.0,
        doc="after the trajectory, descend in OFFBOARD (quintic, peak descend_speed_m_s) to "
            "this height above take-off, then NAV_LAND; null = NAV_LAND where it ended")
    descend_speed_m_s: float = param(3.0, unit="m/s", gt=0.0, le=10.0,
                                     doc="peak vertical speed of that descent")
    land_timeout_s: float = param(120.0, unit="s", gt=0.0, le=3600.0,
                                  doc="wait this long for the disarm after NAV_LAND")
    yaw_rate_feedforward: bool = param(False, doc="send body_yaw_rate as yaw feed-forward "
                                                  "(type_mask 0x03 instead of 0x07)")
    stream_while_landing: bool = param(True, doc="keep a hold-position setpoint stream during "
                                                 "the final NAV_LAND (PX4 ignores it outside "
                                                 "OFFBOARD; a lockstep simulator steps on it)")
    delay_compensation: bool = param(True, doc="predict the state at the time the setpoint "
                                               "will act, over the loop delay measured with "
                                               "TIMESYNC (offboard/control/predict.py); off: "
                                               "the law sees the sample as it is")
    timesync_rate_hz: float = param(5.0, unit="Hz", gt=0.0, le=100.0,
                                    doc="TIMESYNC requests that measure the loop delay")
    delay_max_s: float = param(0.2, unit="s", gt=0.0, le=1.0,
                               doc="a measured loop delay above this is discarded")
    inner_loop_delay_s: float = param(0.0, unit="s", ge=0.0, le=1.0,
                                      doc="the autopilot's attitude lag (best-fit pure delay; "
                                          "PX4 SIH at its defaults: about 0.2 s), added to the "
                                          "measured loop delay as the predictor's horizon; 0: "
                                          "the attitude taken to follow at once")
    attitude_filter_hz: float = param(0.0, unit="Hz", ge=0.0, le=100.0,
                                      doc="first-order low-pass on the roll and pitch sent (the "
                                          "predictor takes them as sent); 0: off")
    predictor_bias_rad_s: float = param(
        0.0, unit="rad/s", ge=0.0, le=50.0,
        doc="bandwidth of a velocity observer of the model's mismatch (mass, drag, wind), an "
            "acceleration the predictor adds to the commands' (predict.observe_bias); 0: off")
    position_observer_rad_s: float = param(
        0.0, unit="rad/s", ge=0.0, le=50.0,
        doc="bandwidth of a position observer (predict.observe_position) fed the reported "
            "positions and the commands' model acceleration, not the reported velocity: its "
            "velocity and mismatch replace the reported velocity and predictor_bias_rad_s's "
            "observer in the predictor and the law; 0: off")
    estimator_model: EstimatorModelConfig = param(default_factory=EstimatorModelConfig)

    def _check(self) -> None:
        if self.dt_min_s > self.dt_max_s:
            raise ConfigError("dt_min_s", f"must be <= dt_max_s = {self.dt_max_s} s")
        if self.metrics_start_s >= self.track_vehicle_s:
            raise ConfigError("metrics_start_s", f"must be < track_vehicle_s = {self.track_vehicle_s} s")


@dataclass(frozen=True)
class MonteCarloConfig:
    """offboard montecarlo / tune: each member draws every [low, high] range uniformly.

    The defaults are the flight-core issue's robustness ranges (each bound there was tested
    alone: plant mass and inertia up to 1.3 x, disturbance up to 5 x, link delay up to 20 ms);
    drag, gusts and the initial-state perturbation are off unless widened.
    """
    mass_scale: tuple[float, float] = param((1.0, 1.3), gt=0.0, le=10.0, doc="plant.mass_scale")
    inertia_scale: tuple[float, float] = param((1.0, 1.3), gt=0.0, le=10.0, doc="plant.inertia_scale")
    drag_scale: tuple[float, float] = param((1.0, 1.0), ge=0.0, le=100.0, doc="plant.drag_scale")
    disturbance_scale: tuple[float, float] = param((1.0, 5.0), ge=0.0, le=1e3,
                                                   doc="scenario.disturbance.scale")
    gust_std_m_s2: tuple[float, float] = param((0.0, 0.0), unit="m/s^2", ge=0.0, le=100.0,
                                               doc="per-member gust std (all axes); high > 0 "
                                                   "turns on seeded gusts, one seed per member")
    gust_tau_s: float = param(0.5, unit="s", gt=0.0, le=100.0)
    initial_pos_offset_m: float = param(0.0, unit="m", ge=0.0, le=100.0,
                                        doc="uniform in +-offset on each axis of scenario.initial.pos_m")
    initial_euler_offset_rad: float = param(0.0, unit="rad", ge=0.0, le=1.0,
                                            doc="uniform in +-offset on initial roll and pitch")
    link_delay_s: tuple[float, float] = param((0.0, 0.02), unit="s", ge=0.0, le=1.0,
                                              doc="sim.link_delay_s (rounded to plant steps)")
    success_pos_rms_m: float = param(0.02, unit="m", gt=0.0,
                                     doc="a member succeeds when not diverged and pos_rms_3d_m < this")
    n: int = param(64, ge=1, le=1000000, doc="members (offboard montecarlo --n overrides)")
    seed: int = param(0, ge=0, doc="offboard montecarlo --seed overrides")

    def _check(self) -> None:
        for name in ("mass_scale", "inertia_scale", "drag_scale", "disturbance_scale",
                     "gust_std_m_s2", "link_delay_s"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ConfigError(name, f"must be [low, high] with low <= high (got {[lo, hi]})")


@dataclass(frozen=True)
class Config:
    vehicle: VehicleConfig = param(default_factory=VehicleConfig)
    plant: PlantConfig = param(default_factory=PlantConfig)
    position_controller: PositionControllerConfig = param(default_factory=PositionControllerConfig)
    attitude_controller: AttitudeControllerConfig = param(default_factory=AttitudeControllerConfig)
    baselines: BaselinesConfig = param(default_factory=BaselinesConfig)
    scenario: ScenarioConfig = param(default_factory=ScenarioConfig)
    sim: SimConfig = param(default_factory=SimConfig)
    sitl: SitlConfig = param(default_factory=SitlConfig)
    safety: SafetyConfig = param(default_factory=SafetyConfig)
    daemon: DaemonConfig = param(default_factory=DaemonConfig)
    montecarlo: MonteCarloConfig = param(default_factory=MonteCarloConfig)

    def _check(self) -> None:
        plant_hz = self.sim.plant_rate_hz
        for key, hz in (("position_controller.rate_hz", self.position_controller.rate_hz),
                        ("attitude_controller.rate_hz", self.attitude_controller.rate_hz)):
            ratio = plant_hz / hz
            if hz > plant_hz or abs(ratio - round(ratio)) > 1e-9:
                raise ConfigError(key, f"must divide sim.plant_rate_hz = {plant_hz:g} Hz "
                                       f"(got {hz:g} Hz)")
        if self.position_controller.rate_hz > self.attitude_controller.rate_hz:
            raise ConfigError("position_controller.rate_hz",
                              f"must be <= attitude_controller.rate_hz = "
                              f"{self.attitude_controller.rate_hz:g} Hz")
        v = self.vehicle
        pc = self.position_controller
        tmax = pc.thrust_max_n if pc.thrust_max_n is not None else v.thrust_max_n
        if pc.thrust_max_n is not None and pc.thrust_max_n > v.thrust_max_n * (1 + 1e-12):
            raise ConfigError("position_controller.thrust_max_n",
                              f"must be <= the vehicle's 4 x rotor_thrust_max_n = {v.thrust_max_n:g} N")
        if not (pc.thrust_min_n < v.weight_n < tmax):
            raise ConfigError("position_controller.thrust_min_n",
                              f"thrust range [{pc.thrust_min_n:g}, {tmax:g}] N must contain the "
                              f"vehicle's weight {v.weight_n:.4g} N")
        for name, cfg in (("vehicle", self.vehicle), ("plant", self.plant)):
            tm = cfg.thrust_model
            if tm.kind == "hover" and cfg.rotor_thrust_max_n is not None:
                implied = cfg.weight_n / tm.hover_thrust_norm
                if implied > cfg.thrust_max_n * (1 + 1e-6):
                    raise ConfigError(f"{name}.thrust_model.hover_thrust_norm",
                                      f"implies a full-scale thrust of {implied:.4g} N, above "
                                      f"4 x rotor_thrust_max_n = {cfg.thrust_max_n:.4g} N "
                                      f"(must be >= {cfg.weight_n / cfg.thrust_max_n:.4g})")


# --------------------------------------------------------------------------------------------

def default_config_path(name: str = "flight.yaml") -> Path:
    """Path of a bundled configuration (``configs/`` of the source tree or the installed copy)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "configs" / name, here.parent / "configs" / name):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"bundled config {name!r} not found next to {here}")


_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _yaml(text: str) -> Any:
    """``yaml.safe_load`` on libyaml's parser when PyYAML has it (the same constructor, so the
    same values, ten times faster: Monte Carlo parses four ``--set`` values per member); text
    it refuses is parsed again by PyYAML's own parser, whose error message is the one given."""
    try:
        return yaml.load(text, Loader=_LOADER)
    except yaml.YAMLError:
        return yaml.safe_load(text)


def parse_set_overrides(items: Iterable[str]) -> list[tuple[str, Any]]:
    """Parse ``dotted.key=value`` strings; values are read as YAML scalars/lists."""
    out = []
    for item in items or ():
        if "=" not in item:
            raise ConfigError(item, "override must look like dotted.key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        try:
            value = _yaml(text) if text.strip() != "" else None
        except yaml.YAMLError as exc:
            raise ConfigError(key, f"cannot parse value {text!r}: {exc}") from None
        out.append((key, value))
    return out


def config_from_dict(raw: dict, overrides: Iterable[str] = ()) -> Config:
    raw = copy.deepcopy(raw) if raw else {}
    if not isinstance(raw, dict):
        raise ConfigError("", "the configuration must be a mapping of sections")
    for key, value in parse_set_overrides(overrides):
        set_dotted(raw, key, value)
    return build(Config, raw)


def load_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """Load and validate a YAML config (``None`` = the bundled flight.yaml)."""
    path = Path(path) if path is not None else default_config_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError("", f"cannot read config {path}: {exc}") from None
    try:
        raw = _yaml(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError("", f"{path}: not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise ConfigError("", f"{path}: the configuration must be a mapping of sections")
    return config_from_dict(raw, overrides)


def dump_config(cfg: Config) -> str:
    """The effective configuration as YAML that :func:`load_config` accepts back."""
    return yaml.safe_dump(to_dict(cfg), sort_keys=False, default_flow_style=None)
