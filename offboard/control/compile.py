"""One source, compiled or not (STYLE 16): the marker for the laws and the one place that
compiles them.

A law is a plain function on floats, tuples and arrays. ``@law`` records it in ``LAWS`` and
returns it unchanged: importing a law imports no compiler, so the daemon (which never
compiles) runs the functions as CPython runs them. A simulator that wants them fast calls
:func:`kernel` on its own entry point (a plain function calling the laws): that imports
numba, registers every law with ``numba.extending.register_jitable`` (the same function
object, now also resolvable inside compiled code) and compiles the entry point with
``numba.njit(cache=True)``, without fast-math, so the compiled code computes the same floats.
Without numba, or with ``NUMBA_DISABLE_JIT=1``, :func:`kernel` returns the function itself.
CPython's counterpart is :func:`offboard.control.inline.cpython`: the same source, with the
calls of other laws expanded in place, for the simulators' CPython loops.

``vector_norm(z)`` is CPython's ``math.hypot(*z)``; numba has only the two-argument hypot, so
compiled code gets CPython's algorithm (``Modules/mathmodule.c`` ``vector_norm``) through an
overload registered here, bit-exact whenever the norm is a normal number (a subnormal norm
may differ in its last bit; tests/flight/test_one_source.py).
"""

from __future__ import annotations

import math
import os

LAWS: dict[str, object] = {}          # qualified name -> the one function object
# how compiled code runs the laws: IEEE results as CPython computes them (no fast-math), a
# division by zero gives inf/nan (numpy's model) instead of raising inside a batch kernel, and
# no reference counting (_nrt off): the laws and kernels only index arrays their caller owns
# and allocate none, and with it on, every call level incref'd and decref'd each array
# argument (w0..w2, z, phi and the three arrays inside the gains' RbfParams) with atomic
# instructions, half of the compiled loop's time (perf, issue 13)
_LAW_OPTIONS = {"fastmath": False, "error_model": "numpy", "_nrt": False}


def law(fn):
    """Mark ``fn`` as a law: recorded in :data:`LAWS`, returned unchanged."""
    LAWS[f"{fn.__module__}.{fn.__qualname__}"] = fn
    return fn


@law
def vector_norm(z):
    """sqrt(sum z_i^2), correctly rounded like CPython's ``math.hypot(*z)``."""
    return math.hypot(*z)


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def jit_disabled() -> bool:
    return os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")


_KERNELS: set = set()       # entry points compiled by kernel(): their cache follows the laws


def _laws_stamp() -> tuple:
    """(file, mtime, size) of every module holding a law: part of a kernel's cache key, so that
    an edited law recompiles the kernels that call it (numba keys a cache on the entry
    point's own file only)."""
    import sys
    files = {sys.modules[fn.__module__].__file__ for fn in LAWS.values()}
    return tuple(sorted((f, os.stat(f).st_mtime_ns, os.stat(f).st_size) for f in files))


def _install_cache_locators(caching) -> None:
    """Put, before numba's own file-backed cache locators, the same locators with the laws'
    stamp in the source stamp, for the functions compiled by kernel()."""
    def with_laws(base):
        class Locator(base):
            @classmethod
            def from_function(cls, py_func, py_file):
                if py_func not in _KERNELS:
                    return None
                return super().from_function(py_func, py_file)

            def get_source_stamp(self):
                return (super().get_source_stamp(), _laws_stamp())
        Locator.__name__ = f"Laws{base.__name__}"
        return Locator
    classes = caching.CacheImpl._locator_classes
    bases = [c for c in classes if issubclass(c, caching._SourceFileBackedLocatorMixin)]
    classes[:0] = [with_laws(b) for b in bases]


_REGISTERED: set = set()       # the laws numba resolves inside compiled code so far


def _register() -> None:
    """Make every law known to numba: once the cache locators and vector_norm's overload,
    and at each kernel the laws imported since (a law module imported after the first
    kernel, offline_sim/kernel.py's finite12 after the SITL vehicle's, is then registered
    too)."""
    from numba import extending
    if not _REGISTERED:
        from numba.core import caching
        _install_cache_locators(caching)
        _overload_vector_norm(extending)
    for fn in (*LAWS.values(), _two_square, _hypot):      # vector_norm has its overload
        if fn is not vector_norm and fn not in _REGISTERED:
            extending.register_jitable(**_LAW_OPTIONS)(fn)
            _REGISTERED.add(fn)


def kernel(fn, **options):
    """``fn`` compiled with numba (cache on, no fast-math), every law callable inside it; ``fn``
    itself when numba is missing or disabled. The laws must be imported (so registered) first."""
    if not numba_available() or jit_disabled():
        return fn
    import numba
    _register()
    _KERNELS.add(fn)
    return numba.njit(cache=True, nogil=True, **_LAW_OPTIONS, **options)(fn)


def _overload_vector_norm(extending) -> None:
    @extending.overload(vector_norm, jit_options=_LAW_OPTIONS)
    def _ov(z):
        def impl(z):
            return _hypot(z, len(z))
        return impl


def _two_square(x):
    """(hi, lo) with hi = fl(x x) and hi + lo = x x exactly (Veltkamp-Dekker)."""
    hi = x * x
    c = x * 134217729.0
    xh = c - (c - x)
    xl = x - xh
    lo = xl * xl - (((hi - xh * xh) - xl * xh) - xh * xl)
    return hi, lo


def _hypot(z, n):
    """CPython 3.11+ vector_norm(z[:n]) (compiled code's math.hypot(*z))."""
    mx = 0.0
    found_nan = False
    for i in range(n):
        a = abs(z[i])
        if a != a:
            found_nan = True
        elif a > mx:
            mx = a
    if math.isinf(mx):
        return mx
    if found_nan:
        return math.nan
    if mx == 0.0 or n <= 1:
        return mx
    e = math.frexp(mx)[1]
    pre = 1.0
    if e < -1023:                # ldexp(1, -e) would overflow: CPython divides by DBL_MIN first
        pre = 2.2250738585072014e-308
        e = math.frexp(mx / pre)[1]
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    f1 = 0.0
    f2 = 0.0
    for i in range(n):
        hi, lo = _two_square((z[i] / pre if pre != 1.0 else z[i]) * scale)
        s = csum + hi
        f2 += (csum - s) + hi
        csum = s
        f1 += lo
    h = math.sqrt(csum - 1.0 + (f1 + f2))
    hi, lo = _two_square(h)
    s = csum - hi
    f2 += (csum - s) - hi
    f1 -= lo
    x = s - 1.0 + (f1 + f2)
    h += x / (2.0 * h)
    return pre * (h / scale) if pre != 1.0 else h / scale


def for_kernel(params):
    """A law's parameter NamedTuple (PositionGains, AttitudeGains, RbfParams, MixerGeometry,
    ...) with the types the compiled code is specialised on, derived from its annotations:
    ``float``/``int``/``bool`` fields coerced, ``tuple`` fields as (nested) tuples of floats,
    ``Sequence[float]`` fields (per-node, per-input) as float64 arrays, NamedTuple fields
    converted the same way. One conversion for every law, so a new field needs no packing code."""
    import numpy as np
    hints = type(params).__annotations__
    out = []
    for name in params._fields:
        v = getattr(params, name)
        h = hints[name]
        kind = h if isinstance(h, str) else getattr(h, "__forward_arg__", getattr(h, "__name__", str(h)))
        if hasattr(v, "_fields"):
            out.append(for_kernel(v))
        elif kind in _KERNEL_TYPES:
            out.append(_KERNEL_TYPES[kind](v))
        elif kind.startswith("Sequence"):
            out.append(np.ascontiguousarray(v, dtype=np.float64))
        else:
            raise TypeError(f"{type(params).__name__}.{name}: no kernel type for {kind!r}")
    return type(params)(*out)


_FIELDS_CLASSES: dict = {}     # NamedTuple type -> its slotted twin (fields_class)


def fields_class(nt: type) -> type:
    """The ``__slots__`` twin of the NamedTuple type ``nt`` that :func:`cpython_fields` makes
    (one class per type, made on first use): the same field names, ``_fields``, a repr, and
    pickling (a law object holding one pickles, as with the NamedTuple)."""
    cls = _FIELDS_CLASSES.get(nt)
    if cls is None:
        fields = nt._fields
        cls = type(nt.__name__ + "Fields", (), {
            "__slots__": fields, "_fields": fields, "__module__": __name__,
            "__doc__": f"{nt.__name__}'s fields as slots (offboard.control.compile.cpython_fields)",
            "__repr__": lambda self: f"{type(self).__name__}(" + ", ".join(
                f"{f}={getattr(self, f)!r}" for f in self._fields) + ")",
            "__reduce__": lambda self: (_twin, (nt, tuple(getattr(self, f) for f in self._fields)))})
        _FIELDS_CLASSES[nt] = cls
    return cls


def _twin(nt: type, values):
    """An object of ``fields_class(nt)`` with the fields ``values`` (in nt's order)."""
    out = object.__new__(fields_class(nt))
    for name, v in zip(nt._fields, values):
        object.__setattr__(out, name, v)
    return out


def cpython_fields(params):
    """A law's parameter NamedTuple (PositionGains, AttitudeGains, RbfParams, ...) as CPython
    reads it fastest: an object of its :func:`fields_class` with the same field values
    (NamedTuple fields converted the same way), which the CPython callers of the laws pass
    instead of the NamedTuple. The laws read parameters by attribute (``gn.variant``), which
    both give alike; CPython 3.11 specialises an attribute load from a slot (LOAD_ATTR_SLOT)
    but not from a NamedTuple field (a descriptor call each, about 6x the instructions, tens
    per control step). Compiled code keeps the NamedTuple (:func:`for_kernel`)."""
    return _twin(type(params), [cpython_fields(v) if hasattr(v, "_fields") else v
                                for v in params])


def _float_tuple(v):
    return tuple(_float_tuple(x) for x in v) if isinstance(v, (tuple, list)) else float(v)


# for_kernel's conversion of a field by its annotation (Sequence fields aside)
_KERNEL_TYPES = {"float": float, "int": int, "bool": bool, "tuple": _float_tuple}
