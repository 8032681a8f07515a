"""Thrust map and setpoint encoder: closed-form values, and a property test that nothing
non-finite or out of range is ever encoded."""

import math

import numpy as np
import pytest

from offboard import frames
from offboard.config import load_config
from offboard.control import AttitudeThrustCmd
from offboard.setpoint import (AttitudeTarget, SetpointError, attitude_target_message,
                               check_attitude_target, encode_attitude_target, idle_attitude_target)
from offboard.thrust import ThrustRangeError, full_scale_thrust_n, newton_to_norm, norm_to_newton
from offboard.transport.codec import MavCodec

FLIGHT = load_config()
SIH = load_config(None, ["vehicle.mass_kg=1.0", "vehicle.rotor_thrust_max_n=5.0",
                         "vehicle.thrust_model.kind=rotor_max"])


def test_hover_model_hover_point_and_inverse():
    v = FLIGHT.vehicle          # hover model, hover_thrust_norm 0.5
    assert newton_to_norm(v.weight_n, v) == pytest.approx(0.5, abs=1e-12)
    assert norm_to_newton(0.5, v) == pytest.approx(v.weight_n, rel=1e-12)
    assert full_scale_thrust_n(v) == pytest.approx(2 * 0.74 * 9.81, rel=1e-12)
    for x in np.linspace(0.0, 1.0, 11):
        assert newton_to_norm(norm_to_newton(float(x), v), v) == pytest.approx(x, abs=1e-12)


def test_rotor_max_model_matches_px4_sih_hover():
    # INTERFACE.md 12: 1 kg x g / (4 x 5 N) = 0.49
    assert newton_to_norm(9.81, SIH.vehicle) == pytest.approx(0.4905, abs=1e-12)
    assert norm_to_newton(1.0, SIH.vehicle) == pytest.approx(20.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, -0.1, "1", None])
def test_newton_to_norm_refuses_bad_input(bad):
    with pytest.raises(ThrustRangeError):
        newton_to_norm(bad, FLIGHT.vehicle)


def test_newton_to_norm_above_full_scale_raises_or_clips():
    v = FLIGHT.vehicle
    with pytest.raises(ThrustRangeError, match="above the full-scale"):
        newton_to_norm(15.0, v)
    assert newton_to_norm(15.0, v, clip=True) == 1.0


@pytest.mark.parametrize("bad", [-0.01, 1.01, math.nan, math.inf])
def test_norm_to_newton_refuses_out_of_range(bad):
    with pytest.raises(ThrustRangeError):
        norm_to_newton(bad, FLIGHT.vehicle)


def test_encoder_golden_pairs_and_mask():
    for euler, q in frames.GOLDEN_PAIRS:
        sp = encode_attitude_target(AttitudeThrustCmd(*euler, 7.2594), FLIGHT.vehicle)
        np.testing.assert_allclose(sp.q_ned_frd, q, atol=1e-9)
        assert sp.type_mask == 7
        assert sp.thrust_norm == pytest.approx(7.2594 / (2 * 7.2594), abs=1e-9)


def test_encoder_yaw_rate_feedforward_is_about_body_down():
    sp = encode_attitude_target(AttitudeThrustCmd(0.0, 0.0, 0.0, 5.0, 0.3), FLIGHT.vehicle,
                                yaw_rate_feedforward=True)
    assert sp.type_mask == 3
    # level: counter-clockwise seen from above (ENU +z) is negative about FRD z (down)
    assert sp.body_yaw_rate_frd_rad_s == pytest.approx(-0.3, abs=1e-12)


def _random_cmds(rng, n):
    good = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1.5, 1.5, n),
                            rng.uniform(-6.2, 6.2, n), rng.uniform(0.0, 14.5, n),
                            rng.uniform(-6.0, 6.0, n)])
    return good


ADVERSARIAL = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, -0.0, 4.0, -4.0, 100.0, -1.0]


def test_property_encoder_output_always_valid_or_refused():
    rng = np.random.default_rng(1)
    cmds = _random_cmds(rng, 1500).tolist()
    # adversarial: every field replaced in turn by every adversarial value
    base = [0.1, -0.1, 0.5, 7.0, 0.0]
    for i in range(5):
        for v in ADVERSARIAL:
            c = list(base)
            c[i] = v
            cmds.append(c)
    cmds += rng.uniform(-1e3, 1e3, (800, 5)).tolist()
    accepted = refused = 0
    mav = MavCodec(1, 191).mav
    for c in cmds:
        cmd = AttitudeThrustCmd(*c)
        for ff in (False, True):
            try:
                sp = encode_attitude_target(cmd, FLIGHT.vehicle, yaw_rate_feedforward=ff)
            except SetpointError:
                refused += 1
                ok_in = (all(math.isfinite(x) for x in c) and abs(c[0]) <= math.pi / 2
                         and abs(c[1]) <= math.pi / 2 and abs(c[2]) <= 2 * math.pi
                         and 0.0 <= c[3] <= full_scale_thrust_n(FLIGHT.vehicle))
                if ok_in and not ff:
                    pytest.fail(f"refused a valid command {c}")
                continue
            accepted += 1
            assert all(math.isfinite(x) for x in sp.q_ned_frd)
            assert abs(math.sqrt(sum(x * x for x in sp.q_ned_frd)) - 1.0) < 1e-6
            assert 0.0 <= sp.thrust_norm <= 1.0
            assert math.isfinite(sp.body_yaw_rate_frd_rad_s)
            assert abs(sp.body_yaw_rate_frd_rad_s) <= 2 * math.pi
            # round trip: the wire attitude is the commanded one
            back = frames.paper_euler_from_q_ned_frd(sp.q_ned_frd)
            R1 = frames._rot_zyx(*back)
            R2 = frames._rot_zyx(*c[:3])
            np.testing.assert_allclose(R1, R2, atol=1e-9)
            attitude_target_message(mav, sp, 1234, 1, 1)
    assert accepted > 1200 and refused > 800


@pytest.mark.parametrize("sp", [
    AttitudeTarget((1.0, 0.0, 0.0, 0.1), 0.5, 0.0, 7),        # not unit
    AttitudeTarget((math.nan, 0.0, 0.0, 0.0), 0.5, 0.0, 7),
    AttitudeTarget((1.0, 0.0, 0.0), 0.5, 0.0, 7),             # 3 elements
    AttitudeTarget((1.0, 0.0, 0.0, 0.0), 1.0001, 0.0, 7),
    AttitudeTarget((1.0, 0.0, 0.0, 0.0), -1e-9, 0.0, 7),
    AttitudeTarget((1.0, 0.0, 0.0, 0.0), math.inf, 0.0, 7),
    AttitudeTarget((1.0, 0.0, 0.0, 0.0), 0.5, math.nan, 3),
    AttitudeTarget((1.0, 0.0, 0.0, 0.0), 0.5, 100.0, 3),
    AttitudeTarget((1.0, 0.0, 0.0, 0.0), 0.5, 0.0, 0x80),     # attitude ignored: not ours
])
def test_check_refuses_bad_wire_fields(sp):
    with pytest.raises(SetpointError):
        check_attitude_target(sp)
    with pytest.raises(SetpointError):
        attitude_target_message(MavCodec(1, 191).mav, sp, 0, 1, 1)


def test_message_refuses_bad_time_boot_ms_and_idle_is_level():
    sp = idle_attitude_target(0.0)
    np.testing.assert_allclose(sp.q_ned_frd, frames.GOLDEN_PAIRS[0][1], atol=1e-9)
    assert sp.thrust_norm == 0.0
    with pytest.raises(SetpointError):
        attitude_target_message(MavCodec(1, 191).mav, sp, -1, 1, 1)
    with pytest.raises(SetpointError):
        idle_attitude_target(math.nan)
