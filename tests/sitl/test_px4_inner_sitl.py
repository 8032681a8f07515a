"""The SITL flying PX4's own inner loop (attitude_controller.law: px4, issue 14): selected by
configs/px4-sih.yaml only, its gains served and settable as PX4 parameters, and the vehicle
answering an attitude step as the genuine PX4 SIH does (docs/px4-sih-model.md)."""

import math

import pytest

from offboard.config import default_config_path, load_config
from offboard.control import AttitudeThrustCmd, Px4InnerLoop
from plant_sitl.vehicle import VehicleSim
from plant_sitl import vehicle_jit
from plant_sitl.vehicle_jit import make_vehicle

from .harness import Harness

SIH = default_config_path("px4-sih.yaml")
CONFIGS = ("flight.yaml", "paper.yaml", "sitl.yaml", "sitl-noisy.yaml", "flight-tuned.yaml")


@pytest.mark.parametrize("name", CONFIGS)
def test_the_default_stays_the_papers_sliding_mode_law(name):
    # GIVEN every bundled config but px4-sih.yaml THEN the SITL's attitude law is tsmc
    assert load_config(default_config_path(name)).attitude_controller.law == "tsmc"
    assert load_config(SIH).attitude_controller.law == "px4"


def _step_response(cfg, roll=0.2, seconds=1.0):
    v = VehicleSim(cfg)
    hover = cfg.plant.mass_kg * cfg.plant.gravity_m_s2
    v.x = (0.0, 0.0, 5.0) + (0.0,) * 9
    v.on_ground = False
    v.set_attitude(AttitudeThrustCmd(0.0, 0.0, 0.0, hover, 0.0))
    for _ in range(int(0.5 * cfg.sim.plant_rate_hz)):
        v.step()
    v.set_attitude(AttitudeThrustCmd(roll, 0.0, 0.0, hover, 0.0))
    t, r = [], []
    for k in range(int(seconds * cfg.sim.plant_rate_hz)):
        v.step()
        t.append((k + 1) * v.dt)
        r.append(v.x[6])
    return v, t, r


def _cross(t, r, level):
    return next(ti for ti, ri in zip(t, r) if ri >= level)


def test_the_sitl_vehicle_answers_an_attitude_step_as_px4_sih_does():
    # GIVEN the px4-sih config (PX4's inner loop, SIH's vehicle) in hover
    cfg = load_config(SIH)
    v, t, r = _step_response(cfg)
    assert isinstance(v.att_law, Px4InnerLoop) and v.att_every == 4       # 250 Hz of 1 kHz
    # WHEN the roll target steps by 0.2 rad THEN 10 % is reached after 60-110 ms and 90 %
    # after 250-450 ms (the genuine PX4 against its 0.2 rad jumps: t10 81-105 ms, t90
    # 345-499 ms where it got there, scripts/px4_sysid_figures.py)
    t10, t90 = _cross(t, r, 0.02), _cross(t, r, 0.18)
    assert 0.06 <= t10 <= 0.11, t10
    assert 0.25 <= t90 <= 0.45, t90
    # and it settles on the target (the rate integrators take the drag)
    assert r[-1] == pytest.approx(0.2, abs=0.01)


def test_the_compiled_vehicle_takes_the_px4_law():
    # GIVEN px4-sih.yaml THEN the vehicle is compiled when numba is there (the bit-for-bit
    # comparison with the Python vehicle: tests/sitl/test_vehicle_jit.py), Python otherwise
    cfg = load_config(SIH)
    v = make_vehicle(cfg, backend="auto")
    assert isinstance(v.att_law, Px4InnerLoop)
    assert getattr(v, "backend", "python") == ("jit" if vehicle_jit.AVAILABLE else "python")
    assert type(make_vehicle(cfg, backend="python")) is VehicleSim
    if vehicle_jit.AVAILABLE:
        assert make_vehicle(cfg, backend="jit").backend == "jit"


def test_px4_gains_are_served_and_settable_as_px4_parameters():
    # GIVEN the SITL flying PX4's inner loop
    h = Harness(load_config(SIH))
    h.run(0.2)
    for name in (b"MC_ROLL_P", b"MC_ROLLRATE_P", b"MC_PITCHRATE_MAX", b"IMU_DGYRO_CUTOFF"):
        h.send(h.mav.param_request_read_encode(1, 1, name, -1))
    pv = {r.msg.param_id: r.msg.param_value for r in h.of("PARAM_VALUE")}
    # THEN PX4's names carry SIH's defaults
    assert pv["MC_ROLL_P"] == pytest.approx(4.0) and pv["MC_ROLLRATE_P"] == pytest.approx(0.15)
    assert pv["MC_PITCHRATE_MAX"] == pytest.approx(220.0)
    # WHEN MC_ROLL_P is set THEN the law flies the new gain; out of range is refused
    h.send(h.mav.param_set_encode(1, 1, b"MC_ROLL_P", 6.5, 9))
    assert h.of("PARAM_VALUE")[-1].msg.param_value == pytest.approx(6.5)
    assert h.srv.vehicle.att_law.gains.att_p[0] == pytest.approx(6.5)
    h.send(h.mav.param_set_encode(1, 1, b"MC_ROLL_P", 50.0, 9))
    assert h.of("PARAM_VALUE")[-1].msg.param_value == pytest.approx(6.5)
    assert h.srv.vehicle.att_law.gains.att_p[0] == pytest.approx(6.5)


def test_the_papers_sitl_wires_no_px4_inner_loop_gains():
    # GIVEN the paper's SITL (attitude ANN-TSMC): it serves PX4's whole parameter set, so
    # MC_ROLL_P is there at PX4's default, but only served: the ATC_* gains fly the vehicle
    h = Harness(keep={"PARAM_VALUE"})
    h.run(0.2)
    h.send(h.mav.param_request_list_encode(1, 1))
    h.run(h.t + 0.3)
    names = {r.msg.param_id for r in h.of("PARAM_VALUE")}
    assert "ATC_C1_R" in names and "MC_ROLL_P" in names
    kind = h.srv.params.kind
    assert kind["ATC_C1_R"] == "wired" and kind["MC_ROLL_P"] == "served"
    # WHEN MC_ROLL_P is set THEN it is stored and echoed, and the attitude law is untouched
    gains = h.srv.vehicle.att_law.gains
    h.send(h.mav.param_set_encode(1, 1, b"MC_ROLL_P", 6.5, 9))
    assert h.of("PARAM_VALUE")[-1].msg.param_value == pytest.approx(6.5)
    assert h.srv.vehicle.att_law.gains is gains


def test_a_bad_law_or_gain_names_the_key():
    from offboard.schema import ConfigError
    with pytest.raises(ConfigError, match="attitude_controller.law"):
        load_config(SIH, ["attitude_controller.law=pid"])
    with pytest.raises(ConfigError, match=r"attitude_controller.px4.MC_ROLL_P: must be >= 0"):
        load_config(SIH, ["attitude_controller.px4.MC_ROLL_P=-1"])


@pytest.mark.parametrize("command", ["montecarlo", "tune"])
def test_batched_commands_refuse_the_px4_law_by_name(command, capsys):
    # GIVEN px4-sih.yaml (law px4), which the batched simulator does not fly
    from offboard.cli import main
    # WHEN Monte Carlo or tuning is asked for THEN exit 2 naming the key, no traceback
    assert main([command, "--config", str(SIH)]) == 2
    assert "attitude_controller.law is 'px4'" in capsys.readouterr().err
