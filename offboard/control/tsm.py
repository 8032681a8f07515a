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
def switch(kind: int, s: float, inv_eps: float) -> float:
    """sw(s) for the kind's number (SWITCH_KINDS): sign(s) (0 at 0), sat(s/eps) (s/eps
    limited to [-1, 1]) or tanh(s/eps)."""
    if kind == 0:
        return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    if kind == 1:
        x = s * inv_eps
        return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    return math.tanh(s * inv_eps)


@law
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0 (:func:`switch` 'sign')."""
    return switch(0, x, 0.0)


@law
def sat(x: float) -> float:
    """x limited to [-1, 1] (:func:`switch` 'sat' with eps = 1)."""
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
def surface(e: float, e_dot: float, alpha: float, beta: float) -> float:
    """Terminal sliding variable s = e_dot + alpha |e|^beta sign(e)."""
    if e > 0.0:
        return e_dot + alpha * e ** beta
    if e < 0.0:
        return e_dot + -alpha * (-e) ** beta
    return e_dot + 0.0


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
