"""Configuration: both shipped files load; every refusal names the key and the bound."""
import math

import pytest
import yaml

from offboard.config import ConfigError, config_from_dict, dump_config, load_config
from tests.conftest import CONFIGS

SHIPPED = sorted(p.name for p in CONFIGS.glob("*.yaml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_configs_load_and_round_trip(name):
    cfg = load_config(CONFIGS / name)
    again = config_from_dict(yaml.safe_load(dump_config(cfg)))
    assert again == cfg


def test_paper_yaml_is_the_paper():
    cfg = load_config(CONFIGS / "paper.yaml")
    v = cfg.vehicle
    assert (v.mass_kg, v.arm_length_m, v.gravity_m_s2) == (0.74, 0.2, 9.81)
    assert v.inertia_kg_m2 == (4e-3, 4e-3, 8.4e-3)
    assert cfg.sim.plant_rate_hz == cfg.position_controller.rate_hz == cfg.attitude_controller.rate_hz == 1000
    assert cfg.position_controller.switching == cfg.attitude_controller.switching == "sign"
    assert cfg.plant.rotor_thrust_max_n is None and cfg.position_controller.tilt_max_rad is None
    assert cfg.scenario.trajectory.name == "paper" and cfg.scenario.duration_s == 20


def test_flight_yaml_departures():
    cfg = load_config(CONFIGS / "flight.yaml")
    pc, ac = cfg.position_controller, cfg.attitude_controller
    assert ac.rate_hz >= 3 * pc.rate_hz
    assert pc.switching != "sign" and ac.switching != "sign"
    assert pc.rbf.weight_bound and ac.rbf.weight_bound
    assert pc.tilt_max_rad and ac.torque_max_nm and cfg.plant.rotor_thrust_max_n
    # every departure from the paper carries a comment in the file
    text = (CONFIGS / "flight.yaml").read_text()
    assert text.count("#") >= 15


REFUSALS = [
    # (override, key named in the error, words of the bound)
    ("vehicle.mas_kg=1", "vehicle.mas_kg", "unknown key"),
    ("bogus=1", "bogus", "unknown key"),
    ("vehicle.mass_kg=-1", "vehicle.mass_kg", "> 0"),
    ("vehicle.mass_kg=abc", "vehicle.mass_kg", "number"),
    ("vehicle.inertia_kg_m2=[1, 2]", "vehicle.inertia_kg_m2", "3 elements"),
    ("position_controller.rbf.nodes=2.5", "position_controller.rbf.nodes", "integer"),
    ("position_controller.beta=[1.0, 0.5, 0.5]", "position_controller.beta[0]", "< 1"),
    ("position_controller.tilt_max_rad=2", "position_controller.tilt_max_rad", "< 1.57"),
    ("position_controller.switching=relay", "position_controller.switching", "one of sign, sat, tanh"),
    ("position_controller.eps=0", "position_controller.eps", "> 0"),
    ("position_controller.rbf.gamma=-1", "position_controller.rbf.gamma", ">= 0"),
    ("plant.mass_scale=0", "plant.mass_scale", "> 0"),
    ("scenario.disturbance.scale=-2", "scenario.disturbance.scale", ">= 0"),
    ("sim.link_delay_s=-0.1", "sim.link_delay_s", ">= 0"),
    # cross-field rules
    ("position_controller.rate_hz=300", "position_controller.rate_hz", "must divide sim.plant_rate_hz"),
    ("attitude_controller.rate_hz=50", "position_controller.rate_hz", "<= attitude_controller.rate_hz"),
    ("position_controller.thrust_max_n=5", "position_controller.thrust_min_n", "must contain the vehicle's weight"),
    ("position_controller.thrust_max_n=100", "position_controller.thrust_max_n", "4 x rotor_thrust_max_n"),
    ("vehicle.thrust_model.hover_thrust_norm=0.2", "vehicle.thrust_model.hover_thrust_norm", "must be >="),
    ("vehicle.rotor_thrust_max_n=1.5", "vehicle.rotor_thrust_max_n", "cannot lift"),
    ("vehicle.rotor_thrust_min_n=5", "vehicle.rotor_thrust_min_n", "< rotor_thrust_max_n"),
    ("position_controller.rbf.input_scale=[1, 2, 3, 4]", "position_controller.rbf.input_scale", "6 elements"),
    ("position_controller.rbf.centre_range=[2, -2]", "position_controller.rbf.centre_range", "low <= high"),
    ("scenario.trajectory.name=spiral", "scenario.trajectory.name", "one of"),
]


@pytest.mark.parametrize("override,key,bound", REFUSALS, ids=[r[0] for r in REFUSALS])
def test_refusals_name_the_key_and_the_bound(override, key, bound):
    with pytest.raises(ConfigError) as exc:
        load_config(CONFIGS / "flight.yaml", [override])
    assert exc.value.key == key
    assert bound in str(exc.value)
    assert str(exc.value).startswith(key)


def test_rotor_max_thrust_model_needs_a_rotor_limit():
    with pytest.raises(ConfigError) as exc:
        load_config(CONFIGS / "paper.yaml", ["vehicle.thrust_model.kind=rotor_max"])
    assert exc.value.key == "vehicle.thrust_model.kind"


def test_file_errors_name_the_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("vehicle:\n  mass_kg: 0.74\n  inertia_kg_m2: [0.004, 0.004, -1]\n")
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    assert exc.value.key == "vehicle.inertia_kg_m2[2]"
    p.write_text("vehicle: [1, 2]\n")
    with pytest.raises(ConfigError) as exc:
        load_config(p)
    assert exc.value.key == "vehicle"


def test_non_finite_values_are_refused():
    for o in ("vehicle.mass_kg=.nan", "position_controller.c1=[.inf, 1, 1]"):
        with pytest.raises(ConfigError):
            load_config(CONFIGS / "flight.yaml", [o])


def test_overrides_apply_and_keep_the_rest():
    cfg = load_config(CONFIGS / "flight.yaml", ["plant.mass_scale=1.3", "position_controller.c1=[6, 6, 6]"])
    base = load_config(CONFIGS / "flight.yaml")
    assert cfg.plant.mass_scale == 1.3 and cfg.position_controller.c1 == (6.0, 6.0, 6.0)
    assert cfg.attitude_controller == base.attitude_controller
    with pytest.raises(ConfigError):
        load_config(CONFIGS / "flight.yaml", ["no_equals_sign"])
    assert math.isclose(cfg.plant.true_mass_kg, 1.3 * base.plant.mass_kg)


@pytest.mark.parametrize("key,shape", [
    ("vehicle.inertia_kg_m2", "a list of three numbers, e.g. [0.004, 0.004, 0.0084], or one number for all three"),
    ("montecarlo.mass_scale", "a list of two numbers, e.g. [1.0, 1.3] or one number for both"),
    ("daemon.stop_streams", "a list of integers, e.g. [1, 2]"),
    ("position_controller.rbf.input_scale", "a list of numbers, e.g. [1.0, 2.0]"),
    ("scenario.trajectory.waypoints.points_m", "a list of lists of three numbers, e.g. [[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]]"),
])
def test_a_list_key_given_a_word_says_the_shape_it_expects(key, shape):
    """The shape is read from the field's type (and its default as the example), not written
    per key; the example it gives is a value the key accepts."""
    with pytest.raises(ConfigError) as exc:
        load_config(CONFIGS / "flight.yaml", [f"{key}=abc"])
    assert str(exc.value) == f"{key}: must be {shape} (got 'abc')"
    example = shape.split(", e.g. ", 1)[1].split(" or ")[0].rstrip(",")
    load_config(CONFIGS / "flight.yaml", [f"{key}={example}"])
