"""The compiled vehicle (plant_sitl.vehicle_jit) against the Python VehicleSim, bit for bit,
with either attitude law (the paper's ANN-TSMC, and PX4's inner loop of configs/px4-sih.yaml);
and the server's segments against single steps."""
import dataclasses
import math
import random

import pytest

from offboard.config import default_config_path, load_config
from offboard.control import AttitudeThrustCmd, RefSample
from offboard.control import px4_inner
from plant_sitl import vehicle_jit
from plant_sitl.vehicle import VehicleSim

from .harness import Harness, sitl_config

pytestmark = pytest.mark.skipif(not vehicle_jit.AVAILABLE, reason="numba is not installed")

YAW0 = math.pi / 2
SIH = default_config_path("px4-sih.yaml")


def sih_config(*overrides: str):
    return load_config(SIH, list(overrides))


def _ref(pos, vel=(0.0, 0.0, 0.0), yaw=YAW0):
    return RefSample(tuple(pos), tuple(vel), (0.0, 0.0, 0.0), yaw, 0.0)


# (step count, action) applied to both vehicles: rest on the ground, take-off in ATTITUDE,
# rotor saturation, POSITION flight, a mid-run gains change, motors off in the air (free
# fall onto the ground), a second take-off and a landing in POSITION
SCRIPT = [
    (150, "att", AttitudeThrustCmd(0.0, 0.0, YAW0, 9.0, 0.0)),
    (900, "att", AttitudeThrustCmd(0.4, -0.3, YAW0 + 2.5, 14.0, 0.8)),    # saturates rotors
    (1100, "att", AttitudeThrustCmd(0.02, 0.01, YAW0, 7.4, 0.0)),
    (1300, "pos", _ref((1.0, -0.5, 2.0))),
    (1900, "gains", None),
    (2300, "pos", _ref((1.2, -0.4, 2.2), (0.3, 0.0, 0.0), YAW0 + 0.3)),
    (2700, "off", None),                                                   # free fall
    (3600, "att", AttitudeThrustCmd(0.0, 0.0, YAW0, 10.0, 0.2)),
    (4400, "pos", _ref((0.0, 0.0, 1.0))),
    (4800, "pos", _ref((0.0, 0.0, -0.5), (0.0, 0.0, -0.7))),               # lands
    (6200, "off", None),
]
N_STEPS = 6600


def _gains(cfg):
    ac = cfg.attitude_controller
    if ac.law == "px4":                     # PX4's parameters (PARAM_SET MC_*)
        return dataclasses.replace(ac, px4=dataclasses.replace(
            ac.px4, MC_ROLL_P=6.0, MC_PITCHRATE_P=0.2, MC_YAWRATE_I=0.15, IMU_GYRO_CUTOFF=30.0))
    return dataclasses.replace(ac, alpha=(10.0, 11.0, 9.0), c1=(35.0, 42.0, 30.0), eps=0.12,
                               rbf=dataclasses.replace(ac.rbf, gamma=140.0))


def _apply(v, action, arg, cfg):
    if action == "att":
        v.set_attitude(arg)
    elif action == "pos":
        v.set_position_ref(arg)
    elif action == "off":
        v.motors_off()
    elif action == "gains":
        v.set_attitude_gains(_gains(cfg))


def _observed(v):
    return (v.k, v.x, v.u, v.torque, v.acc_enu, v.rotor_sat, v.on_ground, v.source, v.att_cmd,
            v.stats.as_dict(), v._cos_tilt_min, v._att_cnt, v._pos_cnt, v.astate, v.pstate)


def _assert_same(a, b, where):
    oa, ob = _observed(a), _observed(b)
    names = ("k", "x", "u", "torque", "acc_enu", "rotor_sat", "on_ground", "source", "att_cmd",
             "stats", "cos_tilt_min", "att_cnt", "pos_cnt", "astate", "pstate")
    for name, va, vb in zip(names, oa, ob):
        assert va == vb, f"{name} differs at {where}: {va} != {vb}"
    # same types too (Python floats, not numpy scalars)
    assert all(type(c) is float for c in b.x + b.u + b.torque + b.acc_enu)


@pytest.mark.parametrize("load,overrides", [
    (sitl_config, ()),                                                       # paper sinusoids
    (sitl_config, ("scenario.disturbance.wind_m_s2=[0.3,-0.2,0.1]", "scenario.disturbance.scale=2.0")),
    (sitl_config, ("scenario.disturbance.scale=0.0", "attitude_controller.switching=tanh")),
    # PX4's inner loop (attitude_controller.law: px4): its filters, integrators, allocation
    # and motor lag, with and without the disturbance
    (sih_config, ()),
    (sih_config, ("scenario.disturbance.wind_m_s2=[0.3,-0.2,0.1]", "scenario.disturbance.scale=2.0")),
], ids=["sitl", "sitl-wind", "sitl-tanh", "px4-sih", "px4-sih-wind"])
def test_compiled_vehicle_is_bit_identical_to_python(load, overrides):
    cfg = load(*overrides)
    a = VehicleSim(cfg, YAW0)
    b = vehicle_jit.JitVehicleSim(cfg, YAW0)
    rng = random.Random(7)
    script = list(SCRIPT)
    seen = set()
    k = 0
    while k < N_STEPS:
        while script and script[0][0] == k:
            _, action, arg = script.pop(0)
            _apply(a, action, arg, cfg)
            _apply(b, action, arg, cfg)
        nxt = script[0][0] if script else N_STEPS
        n = min(nxt - k, rng.randint(1, 23))
        for _ in range(n):
            a.step()
        b.advance(n)
        k += n
        _assert_same(a, b, f"k={k}")
        seen.add((a.source, a.on_ground, a.rotor_sat))
    st = a.stats
    # the script went through what it claims (so the comparison covered it)
    assert ("off", True, False) in seen and ("position", False, False) in seen
    assert any(s == "attitude" and not g for s, g, _ in seen)
    assert st.rotor_sat_steps > 0 and st.att_err_max_rad > 0.0 and st.tilt_max_rad > 0.3
    assert st.max_altitude_m > 1.5 and a.on_ground and b.on_ground


@pytest.mark.parametrize("load,thrust_n", [(sitl_config, 9.0), (sih_config, 11.0)],
                         ids=["sitl", "px4-sih"])
def test_gusts_step_in_python_and_agree(load, thrust_n):
    cfg = load("scenario.disturbance.gusts={std_m_s2: [0.5, 0.5, 0.2], tau_s: 1.0, seed: 3}")
    a = VehicleSim(cfg, YAW0)
    b = vehicle_jit.JitVehicleSim(cfg, YAW0)
    for v in (a, b):
        v.set_attitude(AttitudeThrustCmd(0.0, 0.0, YAW0, thrust_n, 0.0))
    for _ in range(40):
        for _ in range(25):
            a.step()
        b.advance(25)
        _assert_same(a, b, f"k={a.k}")
    assert a.x[2] > 0.1


def test_backend_choice():
    cfg = sitl_config()
    assert isinstance(vehicle_jit.make_vehicle(cfg), vehicle_jit.JitVehicleSim)
    assert type(vehicle_jit.make_vehicle(sitl_config("sitl.physics_backend=python"))) is VehicleSim
    # auto falls back for a controller the kernel lacks; an explicit jit refuses it
    assert type(vehicle_jit.make_vehicle(cfg, controller="mb-tsmc")) is VehicleSim
    with pytest.raises(ValueError, match="ann-tsmc"):
        vehicle_jit.make_vehicle(sitl_config("sitl.physics_backend=jit"), controller="mb-tsmc")
    assert Harness(sitl_config("sitl.physics_backend=python")).srv.physics_backend == "python"
    assert Harness().srv.physics_backend == "jit"
    # PX4's inner loop is compiled too, whatever the position controller (the attitude law is
    # PX4's then); plant-sitl --config configs/px4-sih.yaml flies the compiled vehicle
    for controller in ("ann-tsmc", "mb-tsmc"):
        v = vehicle_jit.make_vehicle(sih_config(), controller=controller)
        assert isinstance(v, vehicle_jit.JitVehicleSim)
        assert isinstance(v.att_law, px4_inner.Px4InnerLoop)
    assert Harness(sih_config()).srv.physics_backend == "jit"


def test_the_compiled_px4_vehicle_runs_the_px4_law_function(monkeypatch):
    """Uncompiled (NUMBA_DISABLE_JIT's path: the kernel is vehicle_kernel itself), the px4
    vehicle's kernel calls px4_inner_euler_step, the function Px4InnerLoop.step calls: a
    different law put in its place changes the flight."""
    cfg = sih_config()
    monkeypatch.setattr(vehicle_jit, "_compiled", {"f": vehicle_jit.vehicle_kernel})
    seen = []
    real = vehicle_jit.px4_inner_euler_step

    def spy(g, full_n, s, *rest):
        seen.append(full_n)
        return real(g, full_n, s, *rest)
    monkeypatch.setattr(vehicle_jit, "px4_inner_euler_step", spy)
    v = vehicle_jit.JitVehicleSim(cfg, YAW0)
    v.set_attitude(AttitudeThrustCmd(0.1, 0.0, YAW0, 12.0, 0.0))
    v.advance(40)
    assert len(seen) == 10 and seen[0] == v.att_law.full_n == 20.0         # 250 Hz of 1 kHz
    x = v.x
    # the same flight with the roll gain doubled inside the law: the kernel's result moves
    g = v._args[-1]
    monkeypatch.setattr(vehicle_jit, "px4_inner_euler_step",
                        lambda g, *rest: real(g._replace(att_p=(8.0, 4.0, g.att_p[2])), *rest))
    w = vehicle_jit.JitVehicleSim(cfg, YAW0)
    w.set_attitude(AttitudeThrustCmd(0.1, 0.0, YAW0, 12.0, 0.0))
    w.advance(40)
    assert g.att_p[0] == 4.0 and w.x != x


def _flight(backend: str, chunk: int, load=sitl_config, gain=b"ATC_C1_R", value=45.0):
    """A short OFFBOARD flight through the server with PARAM_SET of an attitude gain, the
    offboard-loss failsafe (RTL, POSITION source) and landing; returns what went on the wire."""
    h = Harness(load(f"sitl.physics_backend={backend}"))
    orig = h.srv.run_steps
    if chunk == 1:
        h.srv.run_steps = lambda n: [h.srv.step() for _ in range(n)]
    h.run(4.2)
    stream = lambda h: h.attitude(h.hover_thrust(2.0))
    h.run(h.t + 0.5, each=stream)
    h.arm()
    h.set_mode(6, 0, base=129)
    h.run(h.t + 4.0, each=stream)
    h.send(h.cli["offboard"].mav.param_set_encode(1, 1, gain, value, 9))
    h.run(h.t + 2.0, each=stream)
    h.run(h.t + 6.0)                              # silence: failsafe, RTL flown in POSITION
    h.srv.run_steps = orig
    wire = [(r.t, r.link, bytes(r.msg.get_msgbuf())) for r in h.rx]
    return wire, h.srv.vehicle.x, h.srv.metrics()


@pytest.mark.parametrize("load,gain,value", [
    (sitl_config, b"ATC_C1_R", 45.0),
    # PX4's inner loop, SIH's vehicle and PX4's estimator noise on the telemetry
    (sih_config, b"MC_ROLL_P", 6.0),
], ids=["sitl", "px4-sih"])
def test_server_segments_and_backends_put_the_same_bytes_on_the_wire(load, gain, value):
    ref_wire, ref_x, ref_m = _flight("python", 1, load, gain, value)
    for backend, chunk in (("python", 0), ("jit", 1), ("jit", 0)):
        wire, x, m = _flight(backend, chunk, load, gain, value)
        assert x == ref_x, (backend, chunk)
        assert m == ref_m, (backend, chunk)
        assert wire == ref_wire, (backend, chunk)
    assert len(ref_wire) > 3000 and ref_m["autopilot"]["failsafes"] == 1
