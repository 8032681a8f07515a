"""Terminal sliding surface and switching functions (eqs. 8, 16), element-wise on 3-vectors.

s = e_dot + alpha |e|^beta sign(e)
d/dt(alpha |e|^beta sign(e)) = alpha beta |e|^(beta-1) e_dot, singular at e = 0; the guard
floors |e| at ``e_min`` in that term only (ERRATA 3).
"""

from __future__ import annotations

import math

from .compile import law

SWITCH_KINDS = {"sign": 0, "sat": 1, "tanh": 2}     # the compiled laws take the kind's number


@law
def switches(kind: int, s0: float, s1: float, s2: float, inv_eps: float):
    """sw(s) on three axes for the kind's number (SWITCH_KINDS): sign(s) (0 at 0), sat(s/eps)
    (s/eps limited to [-1, 1]) or tanh(s/eps)."""
    if kind == 0:
        return (1.0 if s0 > 0.0 else (-1.0 if s0 < 0.0 else 0.0),
                1.0 if s1 > 0.0 else (-1.0 if s1 < 0.0 else 0.0),
                1.0 if s2 > 0.0 else (-1.0 if s2 < 0.0 else 0.0))
    if kind == 1:
        x0 = s0 * inv_eps
        x1 = s1 * inv_eps
        x2 = s2 * inv_eps
        return (1.0 if x0 > 1.0 else (-1.0 if x0 < -1.0 else x0),
                1.0 if x1 > 1.0 else (-1.0 if x1 < -1.0 else x1),
                1.0 if x2 > 1.0 else (-1.0 if x2 < -1.0 else x2))
    return math.tanh(s0 * inv_eps), math.tanh(s1 * inv_eps), math.tanh(s2 * inv_eps)


@law
def switch(kind: int, s: float, inv_eps: float) -> float:
    """sw(s) on one axis (:func:`switches`)."""
    return switches(kind, s, 0.0, 0.0, inv_eps)[0]


@law
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0 (:func:`switches` 'sign')."""
    return switch(0, x, 0.0)


@law
def sat(x: float) -> float:
    """x limited to [-1, 1] (:func:`switches` 'sat' with eps = 1)."""
    return switch(1, x, 1.0)


def switch_constants(kind: str, eps: float) -> tuple[int, float]:
    """(the kind's number, 1/eps) as :func:`switch` takes them (1/eps is 0 for 'sign')."""
    if kind not in SWITCH_KINDS:
        raise ValueError(f"unknown switching function {kind!r}")
    k = SWITCH_KINDS[kind]
    return k, 0.0 if k == 0 else 1.0 / eps


def make_switch(kind: str, eps: float):
    """The reaching-law switching function sw(s) of ``kind`` as a one-argument function."""
    k, inv = switch_constants(kind, eps)
    return lambda s: switch(k, s, inv)


@law
def surfaces(e0: float, e1: float, e2: float, d0: float, d1: float, d2: float, alpha, beta):
    """Terminal sliding variable s = e_dot + alpha |e|^beta sign(e) on three axes (alpha, beta:
    one per axis): (s0, s1, s2)."""
    a, b = alpha[0], beta[0]
    s0 = d0 + (a * e0 ** b if e0 > 0.0 else (-a * (-e0) ** b if e0 < 0.0 else 0.0))
    a, b = alpha[1], beta[1]
    s1 = d1 + (a * e1 ** b if e1 > 0.0 else (-a * (-e1) ** b if e1 < 0.0 else 0.0))
    a, b = alpha[2], beta[2]
    s2 = d2 + (a * e2 ** b if e2 > 0.0 else (-a * (-e2) ** b if e2 < 0.0 else 0.0))
    return s0, s1, s2


@law
def surface(e: float, e_dot: float, alpha: float, beta: float) -> float:
    """s on one axis (:func:`surfaces`)."""
    return surfaces(e, 0.0, 0.0, e_dot, 0.0, 0.0, (alpha, alpha, alpha), (beta, beta, beta))[0]


@law
def linear_surface(e: float, e_dot: float, lam: float) -> float:
    """The linear-surface baseline's s = e_dot + lambda e."""
    return e_dot + lam * e


@law
def surface_rate_term(e: float, e_dot: float, alpha: float, beta: float, e_min: float) -> float:
    """alpha beta |e|^(beta-1) e_dot with |e| floored at e_min (the singularity guard)."""
    a = abs(e)
    if a < e_min:
        a = e_min
    return alpha * beta * a ** (beta - 1.0) * e_dot
