"""Non-singular terminal sliding mode (NTSM), per axis, on plain floats.

Feng, Yu and Man, "Non-singular terminal sliding mode control of rigid manipulators",
Automatica 38 (2002) 2159-2167, for the error dynamics e_ddot = f + b u:

    s = e + (1/beta) sig(e_dot)^(p/q),     1 < p/q < 2,  beta > 0
    e_ddot = -(beta q/p) sig(e_dot)^(2 - p/q) - (c1 s + c2 sw(s))

with sig(x)^a = sign(x) |x|^a (Feng et al. take p, q odd so that x^(p/q) is real; sig() is
the same function for any ratio). Then s_dot = -(p/q)/beta |e_dot|^(p/q - 1) (c1 s + c2
sw(s)), so s s_dot <= 0, and on s = 0, e_dot = -sig(beta e)^(q/p): e reaches 0 in finite time
as with the terminal surface s = e_dot + alpha |e|^beta sign(e) (tsm.py). Every exponent
applied to e_dot is positive (p/q and 2 - p/q), so nothing is singular at e = 0 or at
e_dot = 0; the terminal surface's rate term alpha beta |e|^(beta-1) e_dot is not (ERRATA 3).

Laws on plain floats (the math of one axis; compile.py): the loops' variant 'ntsm'
(position.py's tsmc_core and surface_rate_terms, shared by both loops) calls them with
the model terms of the 'mb' variant.
"""

from __future__ import annotations

from .compile import law


@law
def sig_pow(x: float, a: float) -> float:
    """sign(x) |x|^a (0 at 0)."""
    if x > 0.0:
        return x ** a
    if x < 0.0:
        return -((-x) ** a)
    return 0.0


@law
def ntsm_surface(e: float, e_dot: float, beta: float, p_over_q: float) -> float:
    """s = e + (1/beta) sig(e_dot)^(p/q)."""
    return e + sig_pow(e_dot, p_over_q) / beta


@law
def ntsm_rate_term(e_dot: float, beta: float, p_over_q: float) -> float:
    """(beta q/p) sig(e_dot)^(2 - p/q): the equivalent control's part that cancels the
    surface's e_dot in s_dot (the counterpart of the TSM's alpha beta |e|^(beta-1) e_dot)."""
    return beta / p_over_q * sig_pow(e_dot, 2.0 - p_over_q)
