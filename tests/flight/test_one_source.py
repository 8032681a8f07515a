"""One law, one source (STYLE 16): every user of a law reaches the same function object, no
second definition of a law exists in the packages, compiled code computes CPython's floats,
and the laws' tests also pass with NUMBA_DISABLE_JIT=1 (the pure path, although CI installs
numba)."""

from __future__ import annotations

import ast
import math
import os
import pickle
import random
import re
import subprocess
import sys

import numpy as np
import pytest

from offboard.config import default_config_path, load_config
from offboard.control import attitude, compile as cmp, position, px4_inner, rbf, tsm
from plant_sitl import dynamics, vehicle, vehicle_jit
from offline_sim import batch, kernel, sim
from tests.conftest import REPO

PACKAGES = ("offboard", "plant_sitl", "offline_sim")
# each law and the modules whose code calls it (they must hold the very same object)
USERS = {
    position.position_tsmc: (kernel,),
    attitude.attitude_tsmc: (kernel, vehicle_jit),
    position.tsmc_core: (attitude,),
    rbf.rbf_phi: (position,),
    rbf.rbf_update: (position, attitude),
    rbf.rbf_output: (position,),
    rbf.rbf_norm: (kernel,),
    tsm.surfaces: (position,),
    tsm.switches: (position,),
    tsm.surface_rate_term: (position,),
    dynamics.mix_rotors: (sim, vehicle, vehicle_jit, kernel),
    dynamics.rk4_step: (sim, vehicle_jit, kernel),
    # PX4's inner loop (attitude_controller.law: px4): Px4InnerLoop.step (the Python vehicle)
    # and the compiled vehicle's kernel call the same function
    px4_inner.px4_inner_euler_step: (px4_inner, vehicle_jit),
    **{fn: (px4_inner,) for fn in (px4_inner.px4_inner_step, px4_inner.px4_attitude_rates,
                                   px4_inner.px4_allocate, px4_inner.rate_integral,
                                   px4_inner.lpf2p_step)},
}


def test_every_law_is_registered_once_as_its_modules_function():
    for name, fn in cmp.LAWS.items():
        mod, _, attr = name.rpartition(".")
        assert getattr(sys.modules[mod], attr) is fn, name
    for fn in USERS:
        assert cmp.LAWS[f"{fn.__module__}.{fn.__qualname__}"] is fn


@pytest.mark.parametrize("fn", list(USERS), ids=lambda f: f.__name__)
def test_every_user_calls_the_same_function_object(fn):
    for mod in USERS[fn]:
        assert getattr(mod, fn.__name__) is fn, f"{mod.__name__}.{fn.__name__}"


def _calls(monkeypatch, module, name):
    """Count calls of module.name (the name the callers look up at run time)."""
    seen = []
    real = getattr(module, name)

    def spy(*a, **k):
        seen.append(1)
        return real(*a, **k)
    monkeypatch.setattr(module, name, spy)
    return seen


def test_the_daemons_laws_and_the_python_sims_run_the_law_functions(monkeypatch):
    cfg = load_config(default_config_path("flight.yaml"), ["scenario.duration_s=0.05", "scenario.metrics_start_s=0.01"])
    pos = _calls(monkeypatch, position, "position_tsmc")
    att = _calls(monkeypatch, attitude, "attitude_tsmc")
    mix = _calls(monkeypatch, sim, "mix_rotors")
    step = _calls(monkeypatch, sim, "rk4_step")
    sim.run(cfg)
    assert pos and att and mix and step


def _same_fields(nt, twin):
    assert type(twin) is cmp.fields_class(type(nt)) and twin._fields == nt._fields
    for name, v in zip(nt._fields, nt):
        if hasattr(v, "_fields"):
            _same_fields(v, getattr(twin, name))
        else:
            assert getattr(twin, name) is v, name


def test_the_wrappers_pass_slotted_twins_of_their_gains_which_pickle():
    """The CPython wrappers pass their gains as compile.cpython_fields twins (slot reads): the
    same objects field by field, and a law holding one still pickles, stepping as before."""
    cfg = load_config(default_config_path("flight.yaml"))
    pos = position.PositionTsmc(cfg.position_controller, cfg.vehicle)
    att = attitude.AttitudeTsmc(cfg.attitude_controller, cfg.plant)
    ref = (0.0, 0.0, 1.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0
    meas = (0.01, -0.02, 0.9), (0.05, 0.0, -0.02), 0.0
    for law in (pos, att):
        _same_fields(law.gains, law.gains_slots)
        back = pickle.loads(pickle.dumps(law))
        g, h = law.gains_slots, back.gains_slots
        assert type(h) is type(g) and repr(h) == repr(g) and type(h.rbf) is type(g.rbf)
    step = lambda p: p.step(p.initial_state(), meas, ref, 0.01)
    assert step(pickle.loads(pickle.dumps(pos))) == step(pos)


class _ThroughStep:
    """A law seen only through its methods (not a PositionTsmc or AttitudeTsmc to sim.py)."""

    def __init__(self, law):
        self._law = law

    def __getattr__(self, name):
        return getattr(self._law, name)


@pytest.mark.parametrize("name", ["paper.yaml", "flight.yaml"])
def test_the_python_sims_own_law_calls_fly_as_the_wrappers_steps(monkeypatch, name):
    """sim.py calls position_tsmc and attitude_tsmc itself (weights in the wrappers' lists, the
    command filter's state in locals); through the wrappers' step() the same flight comes out,
    bit for bit, with the same final law states."""
    cfg = load_config(default_config_path(name), ["scenario.duration_s=0.3", "scenario.metrics_start_s=0.1",
                                                  "sim.link_delay_s=0.004", "sim.telemetry_delay_s=0.002"])
    own = sim.run(cfg)
    bp, ba = sim.build_position_law, sim.build_attitude_law
    monkeypatch.setattr(sim, "build_position_law", lambda *a: _ThroughStep(bp(*a)))
    monkeypatch.setattr(sim, "build_attitude_law", lambda *a: _ThroughStep(ba(*a)))
    through = sim.run(cfg)
    assert set(own.trace) == set(through.trace)
    for k, v in own.trace.items():
        assert np.array_equal(v, through.trace[k]), k
    assert {k: v for k, v in own.metrics.items() if "wall" not in k and "rtf" not in k} == \
        {k: v for k, v in through.metrics.items() if "wall" not in k and "rtf" not in k}
    assert own.final_position_state == through.final_position_state
    assert own.final_attitude_state == through.final_attitude_state
    assert type(own.final_attitude_state) is type(through.final_attitude_state)


def test_the_batch_kernel_uncompiled_is_member_chunk_and_compiled_wraps_it():
    f = kernel.chunk()
    assert f is kernel.member_chunk or f.py_func is kernel.member_chunk
    g = vehicle_jit._kernel()
    assert g is vehicle_jit.vehicle_kernel or g.py_func is vehicle_jit.vehicle_kernel


def test_the_compiled_vehicle_runs_px4s_inner_loop_in_its_own_specialisation():
    """configs/px4-sih.yaml's vehicle steps in the one vehicle kernel (its py_func is
    vehicle_kernel), compiled for PX4's gains and state (the sliding-mode law's arguments
    None), so it runs px4_inner_euler_step, the function Px4InnerLoop.step runs."""
    if not vehicle_jit.AVAILABLE:
        pytest.skip("numba is not installed")
    cfg = load_config(default_config_path("px4-sih.yaml"))
    v = vehicle_jit.JitVehicleSim(cfg)
    g = vehicle_jit._kernel()
    assert g is vehicle_jit.vehicle_kernel or g.py_func is vehicle_jit.vehicle_kernel
    assert vehicle_jit.px4_inner_euler_step is px4_inner.px4_inner_euler_step
    if g is not vehicle_jit.vehicle_kernel:
        names = [tuple(getattr(getattr(t, "instance_class", None), "__name__", str(t))
                       for t in sig) for sig in g.signatures]
        px4 = [s for s in names if s[13] == "Px4InnerGains"]
        assert px4 and px4[0][14] == "Px4InnerState" and px4[0][7] == "none", names
    assert isinstance(v.att_law, px4_inner.Px4InnerLoop)


def _defs(path):
    tree = ast.parse(path.read_text(), str(path))
    return [n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def test_no_second_definition_of_a_law():
    """Each law's name is defined once in the packages, and the expressions that identify the
    mixer, the RK4 combination, the terminal surface and the RBF exponent appear only in
    their law's module."""
    names = {fn.__name__ for fn in cmp.LAWS.values()}
    where: dict[str, list[str]] = {}
    text = {}
    for pkg in PACKAGES:
        for p in sorted((REPO / pkg).rglob("*.py")):
            rel = str(p.relative_to(REPO))
            text[rel] = p.read_text()
            for d in _defs(p):
                if d in names:
                    where.setdefault(d, []).append(rel)
    dup = {k: v for k, v in where.items() if len(v) > 1}
    assert not dup, dup
    signatures = {      # regular expressions that only a copy of the law would contain
        "plant_sitl/dynamics.py": (r"h6 \* \(", r"\w \* abs\(\w+\)\) \* ij", r"/ \(?kt_l|/ \(kt \* ",
                                   r"w13 = "),
        "offboard/control/tsm.py": (r"\(-e\w*\) \*\* ",),
        "offboard/control/rbf.py": (r"exp\(base", r"\* decay"),
        "offboard/control/compile.py": (r"_two_square\(z", r"134217729"),
        "offboard/control/position.py": (r"\* sy - \w+ \* cy\) /",),
        "offboard/control/attitude.py": (r"m00 \* a",),
    }
    for home, pats in signatures.items():
        for pat in pats:
            hits = [rel for rel, src in text.items() if re.search(pat, src) and rel != home]
            assert not hits, f"{pat!r} (the law in {home}) also appears in {hits}"


def test_a_planted_second_mixer_is_found(tmp_path):
    """The search is not vacuous: a copy of the mixer's name is seen."""
    probe = REPO / "plant_sitl" / "_probe_second_mixer.py"
    try:
        probe.write_text("def mix_rotors(geo, t, a, b, c):\n    return t\n")
        assert "mix_rotors" in _defs(probe)
        with pytest.raises(AssertionError, match="mix_rotors"):
            test_no_second_definition_of_a_law()
    finally:
        probe.unlink()


def _norms(Z, out):
    for i in range(Z.shape[0]):
        out[i] = cmp.vector_norm(Z[i])


def _steps(g, W, z, phi, X, out):
    for i in range(X.shape[0]):
        (out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5], out[i, 6],
         out[i, 7], out[i, 8], _, _) = position.position_tsmc(
            g, W[0], W[1], W[2], z, phi, X[i, 0], X[i, 1], X[i, 2], X[i, 3], X[i, 4], X[i, 5],
            0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, X[i, 6], 0.001, True)


def test_vector_norm_is_cpythons_hypot_in_python_and_compiled():
    rng = random.Random(5)
    vecs = [[rng.uniform(-1, 1) * 10.0 ** rng.uniform(-8, 3) for _ in range(rng.choice((2, 6, 15)))]
            for _ in range(2000)]
    vecs += [[0.0] * 6, [1e-310, -3e-309, 2e-311], [math.inf, 1.0], [3.0, 4.0]]
    for v in vecs:
        assert cmp._hypot(v, len(v)) == math.hypot(*v) or (math.isnan(math.hypot(*v)))
    if not cmp.numba_available() or cmp.jit_disabled():
        return

    f = cmp.kernel(_norms)
    Z = np.array([v for v in vecs if len(v) == 6])
    out = np.empty(len(Z))
    f(Z, out)
    assert out.tolist() == [math.hypot(*z) for z in Z.tolist()]


def test_position_law_compiled_equals_cpython_bit_for_bit():
    """The compiled position law (numba, through a kernel) gives CPython's floats."""
    cfg = load_config(default_config_path("paper.yaml"))
    law = position.PositionTsmc(cfg.position_controller, cfg.vehicle, "ann")
    g_py, g_k = law.gains, cmp.for_kernel(law.gains)
    n, ni = law.rbf.nodes, law.rbf.n_inputs

    rng = np.random.default_rng(2)
    X = rng.normal(0.0, 0.5, (300, 7))
    W = np.zeros((3, n))
    out = np.empty((300, 9))
    cmp.kernel(_steps)(g_k, W, np.empty(ni), np.empty(n), X, out)
    cols = [[0.0] * n for _ in range(3)]
    ref = []
    for x in X.tolist():
        r = position.position_tsmc(g_py, cols[0], cols[1], cols[2], [0.0] * ni, [0.0] * n,
                                   *x[:6], 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x[6],
                                   0.001, True)
        ref.append(list(r[:9]))
    assert out.tolist() == ref
    assert W.tolist() == cols


def test_the_batch_without_numba_runs_the_same_kernel_in_cpython():
    cfg = load_config(default_config_path("flight.yaml"), ["scenario.duration_s=0.3",
                                                         "scenario.metrics_start_s=0.1"])
    a = batch.run_batch([cfg], record="trace", backend="python")[0]
    s = sim.run(cfg)
    for k, v in s.trace.items():
        assert np.array_equal(v, a.trace[k]), k


def test_the_old_numpy_batch_backend_is_refused_naming_the_new_one(monkeypatch):
    monkeypatch.setenv("PLANT_SITL_BATCH_BACKEND", "numpy")
    with pytest.raises(ValueError, match="PLANT_SITL_BATCH_BACKEND=python"):
        batch.resolve_backend("auto")
    monkeypatch.setenv("PLANT_SITL_BATCH_BACKEND", "python")
    assert batch.resolve_backend("auto") == "python"


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="this is the inner run")
def test_the_laws_tests_pass_with_numba_disabled():
    files = ["tests/flight/test_one_source.py", "tests/flight/test_tsm_rbf.py",
             "tests/flight/test_laws.py", "tests/flight/test_plant.py"]
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-m", "pytest", "-o", "addopts=", "-q", "-x", "-p", "no:cacheprovider", *files],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert " passed" in r.stdout


def test_a_kernels_cache_key_includes_every_law_module():
    """numba keys a cached kernel on its own file; kernel() adds the laws' files, so an edited
    law recompiles the kernels that call it instead of loading stale machine code."""
    files = {f for f, _, _ in cmp._laws_stamp()}
    assert {position.__file__, attitude.__file__, rbf.__file__, tsm.__file__, dynamics.__file__,
            cmp.__file__} <= files
    if cmp.numba_available() and not cmp.jit_disabled():
        from numba.core import caching
        kernel.chunk()
        names = [c.__name__ for c in caching.CacheImpl._locator_classes]
        assert "LawsInTreeCacheLocator" in names and kernel.member_chunk in cmp._KERNELS


def test_without_numba_the_batch_says_once_that_the_fast_extra_makes_it_fast(monkeypatch, capsys):
    monkeypatch.delenv("PLANT_SITL_BATCH_BACKEND", raising=False)
    monkeypatch.setattr(batch, "numba_available", lambda: False)
    monkeypatch.setitem(batch._SAID, "python", False)
    assert batch.resolve_backend("auto") == "python"
    assert batch.resolve_backend("auto") == "python"
    err = capsys.readouterr().err
    assert err.count("[fast]") == 1 and "per member" in err
    with pytest.raises(ValueError, match="needs numba"):
        batch.resolve_backend("jit")


def test_a_law_imported_after_the_first_kernel_is_registered_for_the_next():
    """The SITL vehicle's kernel made first, then the batch kernel, whose module holds a law
    of its own (finite12): the laws registered with numba at the first kernel are completed at
    the next (they were once registered only at the first, and the batch kernel then failed to
    type finite12)."""
    pytest.importorskip("numba")
    code = ("import sys\n"
            "from plant_sitl import vehicle_jit\n"
            "assert 'offline_sim.kernel' not in sys.modules\n"
            "vehicle_jit._kernel()\n"
            "from offboard.config import default_config_path, load_config\n"
            "from offline_sim.sim import run_compiled\n"
            "cfg = load_config(default_config_path('flight.yaml'), ['scenario.duration_s=0.05',"
            " 'scenario.metrics_start_s=0.0'])\n"
            "res, _ = run_compiled(cfg)\n"
            "print('ok', res.metrics['diverged'])\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       cwd=REPO)
    assert r.returncode == 0 and r.stdout.strip() == "ok False", r.stderr[-2000:]
