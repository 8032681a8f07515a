"""Terminal sliding surface and switching functions (eqs. 8, 16), element-wise on 3-vectors.

s = e_dot + alpha |e|^beta sign(e)
d/dt(alpha |e|^beta sign(e)) = alpha beta |e|^(beta-1) e_dot, singular at e = 0; the guard
floors |e| at ``e_min`` in that term only (ERRATA 3).
"""

from __future__ import annotations

import math


def sign(x: float) -> float:
    """sign(x) with sign(0) = 0."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def sat(x: float) -> float:
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


def make_switch(kind: str, eps: float):
    """The reaching-law switching function sw(s): sign(s), sat(s/eps) or tanh(s/eps)."""
    if kind == "sign":
        return sign
    inv = 1.0 / eps
    if kind == "sat":
        def sw_sat(s: float) -> float:
            x = s * inv
            return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        return sw_sat
    if kind == "tanh":
        tanh = math.tanh
        def sw_tanh(s: float) -> float:
            return tanh(s * inv)
        return sw_tanh
    raise ValueError(f"unknown switching function {kind!r}")


def surface(e: float, e_dot: float, alpha: float, beta: float) -> float:
    """Terminal sliding variable s = e_dot + alpha |e|^beta sign(e)."""
    if e > 0.0:
        return e_dot + alpha * e ** beta
    if e < 0.0:
        return e_dot - alpha * (-e) ** beta
    return e_dot


def surface_rate_term(e: float, e_dot: float, alpha: float, beta: float, e_min: float) -> float:
    """alpha beta |e|^(beta-1) e_dot with |e| floored at e_min (the singularity guard)."""
    a = abs(e)
    if a < e_min:
        a = e_min
    return alpha * beta * a ** (beta - 1.0) * e_dot
