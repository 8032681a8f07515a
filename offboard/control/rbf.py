"""Radial-basis-function network of the paper (eqs. 10, 18) and its adaptive law (eqs. 12, 20).

Basis (ERRATA 1): phi_j(z) = exp(-|z_n - c_j 1|^2 / (2 mu^2)), with z_n = z / scale and the
scalar centre c_j repeated on every input component. Because every centre lies on the
diagonal, |z_n - c_j 1|^2 = S2 - 2 c_j S1 + n c_j^2 with S1 = sum(z_n), S2 = sum(z_n^2): the
whole basis costs O(n + l), not O(n l).

Output y = W^T phi (W is l x 3, stored as 3 columns, one per output axis).
Adaptive law (ERRATA 8): W_dot = gamma (phi s^T - sigma W), integrated with forward Euler over
the loop period, then projected onto |W|_F <= bound. ``literal_sign`` takes the printed sign
(W_dot = -gamma phi s^T), kept so the paper's text can be compared.
"""

from __future__ import annotations

import math
from math import exp
from typing import NamedTuple, Sequence

from .compile import law, vector_norm

Weights = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]


class RbfParams(NamedTuple):
    """What the RBF laws read; the per-node and per-input fields are tuples in CPython and
    arrays in the compiled kernels (the same code indexes both)."""
    nodes: int
    n_inputs: int
    inv_scale: Sequence[float]
    unit: bool                  # every input scale is 1
    k2: float                   # 1 / (2 mu^2)
    inv_n: float
    lin: Sequence[float]        # exponent_j = -k2 S2 + lin_j S1 + const_j
    const: Sequence[float]
    gamma: float
    leakage: float
    e_mod: float
    bound: float                # inf: no projection
    sign: float                 # -1 for the paper's printed sign (literal_sign)


@law
def rbf_basis(net, z, phi) -> bool:
    """phi(z) into ``phi`` (eqs. 10, 18); ``z`` is scaled in place. False when every Gaussian
    underflowed to exactly 0."""
    if net.unit:
        s1 = 0.0
        for v in z:
            s1 += v
    else:
        s1 = rbf_scale(net, z)
    return rbf_phi(net, z, s1, phi)


@law
def rbf_scale(net, z) -> float:
    """z scaled in place to the network's input (z_n = z / input_scale, ERRATA 1); returns the
    sum of the scaled inputs, in input order from 0.0."""
    s1 = 0.0
    for i, c in enumerate(net.inv_scale):
        v = z[i] * c
        z[i] = v
        s1 += v
    return s1


@law
def rbf_phi(net, z, s1: float, phi) -> bool:
    """phi into ``phi`` from the already scaled input ``z`` and its sum ``s1`` (summed in
    input order from 0.0, as :func:`rbf_basis` does; a caller that fills z can sum as it
    fills). False when every Gaussian underflowed to exactly 0."""
    nodes = net.nodes
    k2 = net.k2
    h = vector_norm(z)          # correctly rounded sum of squares
    s2 = h * h
    # the largest exponent over any centre c is -k (S2 - S1^2 / n); below -746 every
    # exp() is exactly 0.0 in double precision, so skip evaluating them
    if k2 * (s2 - s1 * s1 * net.inv_n) > 746.0:
        for j in range(nodes):
            phi[j] = 0.0
        return False
    base = -k2 * s2
    lin = net.lin
    const = net.const
    anyp = False
    for j in range(nodes):
        v = exp(base + lin[j] * s1 + const[j])
        phi[j] = v
        if v != 0.0:
            anyp = True
    return anyp


@law
def dot(a, b, n: int) -> float:
    """sum_j a_j b_j over the first n elements, in order."""
    acc = 0.0
    for j in range(n):
        acc += a[j] * b[j]
    return acc


@law
def rbf_output(w0, w1, w2, phi):
    """y = W^T phi (one column per output axis; each sum in node order, as :func:`dot`). The
    columns and phi hold one element per node (zip runs over them without an index)."""
    y0 = 0.0
    y1 = 0.0
    y2 = 0.0
    for a0, a1, a2, p in zip(w0, w1, w2, phi):
        y0 += a0 * p
        y1 += a1 * p
        y2 += a2 * p
    return y0, y1, y2


@law
def rbf_update(net, w0, w1, w2, phi, anyp: bool, s0: float, s1: float, s2: float,
               dt: float) -> bool:
    """One forward-Euler step of W_dot = gamma (phi s^T - sigma W) (eqs. 12, 20, ERRATA 8)
    on the columns in place, then the projection onto |W|_F <= bound. False when W is
    unchanged (frozen, or nothing to learn and no leakage)."""
    gamma = net.gamma
    forget = net.leakage
    e_mod = net.e_mod
    if e_mod != 0.0:
        forget += e_mod * math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if gamma == 0.0 or (not anyp and forget == 0.0):
        return False
    g = gamma * dt * net.sign
    g0 = g * s0
    g1 = g * s1
    g2 = g * s2
    if forget != 0.0:
        decay = 1.0 - gamma * dt * forget
        if decay < 0.0:
            decay = 0.0
        for j, p in enumerate(phi):
            w0[j] = w0[j] * decay + p * g0
            w1[j] = w1[j] * decay + p * g1
            w2[j] = w2[j] * decay + p * g2
    else:
        for j, p in enumerate(phi):
            w0[j] = w0[j] + p * g0
            w1[j] = w1[j] + p * g1
            w2[j] = w2[j] + p * g2
    bound = net.bound
    if bound < math.inf:
        # |W|_F^2 as dot(w0, w0) + dot(w1, w1) + dot(w2, w2), the three sums in one pass
        q0 = q1 = q2 = 0.0
        for a0, a1, a2 in zip(w0, w1, w2):
            q0 += a0 * a0
            q1 += a1 * a1
            q2 += a2 * a2
        n2 = q0 + q1 + q2
        if n2 > bound * bound:
            f = bound / math.sqrt(n2)
            for j in range(net.nodes):
                w0[j] = w0[j] * f
                w1[j] = w1[j] * f
                w2[j] = w2[j] * f
    return True


@law
def rbf_norm(w0, w1, w2, nodes: int) -> float:
    """|W|_F (Figs. 2-3 plot it)."""
    return math.sqrt(0.0 + dot(w0, w0, nodes) + dot(w1, w1, nodes) + dot(w2, w2, nodes))


class LawBuffers:
    """A CPython law wrapper's work memory: the weight columns as three lists, which the laws
    adapt in place, and the work buffers z (n_inputs) and phi (nodes).

    The state the wrapper returns keeps its weights as tuples (immutable: the law stays pure).
    The lists are copy-on-write against them; a wrapper's step does, inline (a method call
    each would cost more than the check)::

        if w is not b.holds:        # the lists hold w after the step that returned it
            b.load(w)
        b.holds = None              # unknown until the step returns (one that raises leaves it so)
        changed = <the law, adapting b.w0..b.w2 in place>
        if changed:
            w = (tuple(b.w0), tuple(b.w1), tuple(b.w2))
        b.holds = w

    One object per law instance, not re-entrant (one step at a time, as every loop steps its
    law)."""

    __slots__ = ("w0", "w1", "w2", "z", "phi", "holds")

    def __init__(self, n_inputs: int, nodes: int):
        self.w0 = [0.0] * nodes
        self.w1 = [0.0] * nodes
        self.w2 = [0.0] * nodes
        self.z = [0.0] * n_inputs
        self.phi = [0.0] * nodes
        self.holds = None       # the Weights the lists equal (a reference: its id stays unique)

    def load(self, w: Weights) -> None:
        """Make w0..w2 hold the weights w (before a step adapts them in place)."""
        self.w0[:] = w[0]
        self.w1[:] = w[1]
        self.w2[:] = w[2]

    def weights(self) -> Weights:
        """The weights the lists w0..w2 hold now, as a state keeps them (tuples)."""
        return (tuple(self.w0), tuple(self.w1), tuple(self.w2))


class RbfNetwork:
    """The network's constants (:class:`RbfParams`) and tuple-valued wrappers of the laws."""

    __slots__ = ("nodes", "n_inputs", "centres", "params")

    def __init__(self, nodes: int, n_inputs: int, centres: Sequence[float], width: float,
                 scale: Sequence[float] | None = None, gamma: float = 1.0, leakage: float = 0.0,
                 bound: float | None = None, literal_sign: bool = False,
                 e_modification: float = 0.0):
        if len(centres) != nodes:
            raise ValueError("one centre per node")
        self.nodes = nodes
        self.n_inputs = n_inputs
        self.centres = tuple(float(c) for c in centres)
        scale = tuple(scale) if scale is not None else (1.0,) * n_inputs
        if len(scale) != n_inputs:
            raise ValueError(f"scale must have {n_inputs} elements")
        inv_scale = tuple(1.0 / s for s in scale)
        width = float(width)
        k = 1.0 / (2.0 * width * width)
        # exponent_j = -k (S2 - 2 c_j S1 + n c_j^2) = -k S2 + lin_j S1 + const_j
        self.params = RbfParams(
            nodes, n_inputs, inv_scale, all(s == 1.0 for s in scale), k, 1.0 / n_inputs,
            tuple(2.0 * k * c for c in self.centres), tuple(-k * n_inputs * c * c for c in self.centres),
            float(gamma), float(leakage), float(e_modification),
            math.inf if bound is None else float(bound), -1.0 if literal_sign else 1.0)

    @classmethod
    def from_config(cls, cfg, literal_sign: bool = False) -> "RbfNetwork":
        """Build from an :class:`offboard.config.RbfConfig`."""
        return cls(cfg.nodes, cfg.input_dim, cfg.centres(), cfg.width, cfg.expanded_scale(),
                   cfg.gamma, cfg.leakage, cfg.weight_bound, literal_sign=literal_sign,
                   e_modification=cfg.e_modification)

    def zero_weights(self) -> Weights:
        z = (0.0,) * self.nodes
        return (z, z, z)

    def basis(self, z: Sequence[float]) -> tuple[float, ...]:
        """phi(z), length ``nodes``."""
        phi = [0.0] * self.nodes
        rbf_basis(self.params, list(z), phi)
        return tuple(phi)

    @staticmethod
    def output(w: Weights, phi: Sequence[float]) -> tuple[float, float, float]:
        """y = W^T phi."""
        return rbf_output(w[0], w[1], w[2], phi)

    def update(self, w: Weights, phi: Sequence[float], s: Sequence[float], dt: float) -> Weights:
        """One forward-Euler step of the adaptive law, with leakage and projection."""
        cols = [list(w[0]), list(w[1]), list(w[2])]
        if not rbf_update(self.params, cols[0], cols[1], cols[2], phi, any(phi), s[0], s[1], s[2], dt):
            return w
        return (tuple(cols[0]), tuple(cols[1]), tuple(cols[2]))

    @staticmethod
    def norm(w: Weights) -> float:
        """Frobenius norm |W|_F (Figs. 2-3 plot it)."""
        return rbf_norm(w[0], w[1], w[2], len(w[0]))
