"""offboard.control.inline: the laws with their calls of other laws expanded (CPython's fast
path) are generated from the laws' own source and compute the laws' floats bit for bit, and the
simulators that use them fly the same flights as with the plain laws."""

from __future__ import annotations

import dis
import importlib
import math
import sys
import textwrap

import numpy as np
import pytest

from offboard.config import default_config_path, load_config
from offboard.control import attitude, compile as cmp, inline, position, rbf, tsm
from plant_sitl import dynamics
from offline_sim import sim


def _globals_read(fn) -> set[str]:
    return {i.argval for i in dis.get_instructions(fn) if i.opname == "LOAD_GLOBAL"}


@pytest.mark.parametrize("law, expanded", [
    (position.position_tsmc, {position.tsmc_core, rbf.rbf_phi, rbf.rbf_output, rbf.rbf_update,
                              tsm.surfaces, tsm.switches, cmp.vector_norm,
                              position.limit_thrust_vector, position.thrust_vector_to_attitude}),
    (attitude.attitude_tsmc, {attitude.filter_axes, position.tsmc_core, rbf.rbf_phi,
                              rbf.rbf_output, rbf.rbf_update, tsm.surfaces, tsm.switches,
                              cmp.vector_norm}),
    (dynamics.rk4_step, {dynamics.plant_deriv}),
], ids=lambda v: getattr(v, "__name__", ""))
def test_an_expanded_law_is_generated_from_the_law_and_calls_none_of_the_laws_it_expanded(law, expanded):
    f = inline.cpython(law)
    assert f is not law and f.__wrapped__ is law and f.__doc__ == law.__doc__
    assert expanded <= f.__inlined__ and all(cmp.LAWS[f"{g.__module__}.{g.__qualname__}"] is g
                                             for g in f.__inlined__)
    assert not {g.__name__ for g in f.__inlined__} & _globals_read(f)
    assert inline.cpython(law) is f                     # generated once, while the modules hold


def test_a_law_that_calls_no_law_and_a_function_that_is_no_law_are_given_back_unchanged():
    assert inline.cpython(dynamics.mix_rotors) is dynamics.mix_rotors
    assert inline.cpython(math.hypot) is math.hypot
    assert inline.cpython(sim.run) is sim.run


_POSITION_CASES = [
    ("ann", []),
    ("ann", ["position_controller.switching=sat", "position_controller.rbf.input=errors",
             "position_controller.rbf.input_scale=[0.5,0.5,0.5,2.0,2.0,2.0]",
             "position_controller.rbf.leakage=0.3", "position_controller.rbf.weight_bound=0.2",
             "position_controller.tilt_max_rad=0.3", "position_controller.thrust_max_n=9.0",
             "position_controller.thrust_min_n=6.0"]),
    ("ann", ["position_controller.switching=tanh", "position_controller.rbf.e_modification=0.5",
             "position_controller.rbf.freeze_when_saturated=true",
             "position_controller.thrust_max_n=8.0", "position_controller.thrust_xy_margin_n=1.0"]),
    ("mb", []), ("linear", ["position_controller.switching=sat"]), ("ntsm", []),
]


@pytest.mark.parametrize("variant, overrides", _POSITION_CASES)
def test_the_expanded_position_law_gives_the_laws_floats_and_weights(variant, overrides):
    cfg = load_config(default_config_path("paper.yaml"), overrides)
    law = position.PositionTsmc(cfg.position_controller, cfg.vehicle, variant)
    fast = inline.cpython(position.position_tsmc)
    g, n, ni = law.gains_slots, law.rbf.nodes, law.rbf.n_inputs
    cols = {k: [[0.0] * n for _ in range(3)] for k in ("law", "fast")}
    rng = np.random.default_rng(3)
    for i, x in enumerate(rng.normal(0.0, 0.8, (400, 16)).tolist()):
        if i % 50 == 7:
            x[:6] = [0.0] * 6                              # zero errors: sign(0), |e|^beta at 0
        args = (*x[:15], x[15], 0.001, i % 9 != 0)
        outs = {k: fn(g, *cols[k], [0.0] * ni, [0.0] * n, *args)
                for k, fn in (("law", position.position_tsmc), ("fast", fast))}
        assert outs["fast"] == outs["law"], i
        assert cols["fast"] == cols["law"], i


@pytest.mark.parametrize("variant, overrides", [
    ("ann", []),
    ("ann", ["attitude_controller.switching=sat", "attitude_controller.rbf.input=errors",
             "attitude_controller.rbf.input_scale=[1.0,1.0,1.0,4.0,4.0,4.0]",
             "attitude_controller.rbf.weight_bound=0.05", "attitude_controller.torque_max_nm=[0.01,0.01,0.005]",
             "attitude_controller.rbf.freeze_when_saturated=true"]),
    ("mb", []), ("linear", []), ("ntsm", ["attitude_controller.switching=tanh"]),
])
def test_the_expanded_attitude_law_gives_the_laws_floats_and_weights(variant, overrides):
    cfg = load_config(default_config_path("paper.yaml"), overrides)
    law = attitude.AttitudeTsmc(cfg.attitude_controller, cfg.plant, variant)
    fast = inline.cpython(attitude.attitude_tsmc)
    g, n, ni, fm = law.gains_slots, law.rbf.nodes, law.rbf.n_inputs, law.filter.matrix(0.001)
    cols = {k: [[0.0] * n for _ in range(3)] for k in ("law", "fast")}
    flt = {k: (0.0,) * 6 for k in cols}
    rng = np.random.default_rng(4)
    for i, x in enumerate(rng.normal(0.0, 0.6, (400, 10)).tolist()):
        outs = {}
        for k, fn in (("law", attitude.attitude_tsmc), ("fast", fast)):
            outs[k] = fn(g, *cols[k], [0.0] * ni, [0.0] * n, fm, *x, *flt[k], 0.001, i % 7 != 0)
            flt[k] = outs[k][11:]
        assert outs["fast"] == outs["law"], i
        assert cols["fast"] == cols["law"], i


def test_the_expanded_rk4_step_gives_the_laws_state():
    cfg = load_config(default_config_path("flight.yaml"))
    c = dynamics.plant_constants(dynamics.plant_params(cfg.plant))
    fast = inline.cpython(dynamics.rk4_step)
    rng = np.random.default_rng(5)
    for x in rng.normal(0.0, 1.0, (300, 23)).tolist():
        args = (c, 0.001, tuple(x[:12]), (7.0 + x[12], *x[13:16], 50.0 * x[16]), tuple(x[17:23]))
        assert fast(*args) == dynamics.rk4_step(*args)


@pytest.mark.parametrize("name", ["paper.yaml", "flight.yaml"])
def test_the_python_sim_flies_the_same_flight_with_the_plain_laws(monkeypatch, name):
    cfg = load_config(default_config_path(name), ["scenario.duration_s=0.4", "scenario.metrics_start_s=0.1"])
    fast = sim.run(cfg)
    monkeypatch.setattr(sim, "cpython", lambda fn: fn)
    plain = sim.run(cfg)
    for k, v in fast.trace.items():
        assert np.array_equal(v, plain.trace[k]), k
    assert fast.final_position_state == plain.final_position_state
    assert fast.final_attitude_state == plain.final_attitude_state


# -- the expander on small laws of its own ------------------------------------------------------

_TOY = '''
from offboard.control.compile import law
K = 10.0


@law
def clip(x, lo, hi):
    """Early returns."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@law
def scaled(a, b):
    a = a * K                 # assigns its parameter; reads a global the caller shadows
    return a + b, b


@law
def swap(a, b):
    return b, a


@law
def first_over(xs, t):
    for i, v in enumerate(xs):
        if v > t:
            return i          # a return inside a loop: not expanded
    return -1


@law
def outer(x, y, K):
    """K is a local here, the global K of `scaled` is another object."""
    c = clip(x, -1.0, 1.0)
    p, q = scaled(c, y)
    p, q = swap(p, q)
    j = first_over([p, q, K], 0.5)
    d = clip(x + y, -K, K)
    return p, q, j, d, c
'''


def test_the_expander_keeps_each_names_meaning(tmp_path, monkeypatch):
    (tmp_path / "toy_laws_for_inline.py").write_text(textwrap.dedent(_TOY))
    monkeypatch.syspath_prepend(str(tmp_path))
    saved = dict(cmp.LAWS)
    try:
        toy = importlib.import_module("toy_laws_for_inline")
        f = inline.cpython(toy.outer)
        assert f.__inlined__ == {toy.clip, toy.scaled, toy.swap}      # not first_over
        assert "first_over" in _globals_read(f) and not {"clip", "scaled", "swap"} & _globals_read(f)
        for x in (-3.0, -0.5, 0.0, 0.7, 2.0):
            for y in (-20.0, -0.1, 0.3, 4.0):
                for k in (0.25, 3.0):
                    assert f(x, y, k) == toy.outer(x, y, k), (x, y, k)
    finally:
        cmp.LAWS.clear()
        cmp.LAWS.update(saved)
        sys.modules.pop("toy_laws_for_inline", None)


def test_a_law_re_bound_in_its_module_is_called_by_what_is_generated_after(monkeypatch):
    """scripts/finding_mb_tsmc.py wraps tsmc_core in the laws' modules around its runs: the
    expanded laws asked for then call the wrapper, and the expansion comes back after."""
    before = inline.cpython(position.position_tsmc)
    seen = []
    real = position.tsmc_core

    def wrapped(*a):
        seen.append(1)
        return real(*a)
    monkeypatch.setattr(position, "tsmc_core", wrapped)
    during = inline.cpython(position.position_tsmc)
    assert during is not before and position.tsmc_core not in during.__inlined__
    cfg = load_config(default_config_path("paper.yaml"), ["scenario.duration_s=0.01",
                                                          "scenario.metrics_start_s=0.0"])
    sim.run(cfg)
    assert len(seen) == 10                 # one per position step (1 kHz, 10 ms)
    monkeypatch.undo()
    after = inline.cpython(position.position_tsmc)
    assert real in after.__inlined__ and "tsmc_core" not in _globals_read(after)
