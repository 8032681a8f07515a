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
from itertools import repeat
from operator import add, mul
from typing import Sequence

Weights = tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]


class RbfNetwork:
    __slots__ = ("nodes", "n_inputs", "centres", "width", "inv_scale", "gamma", "leakage",
                 "bound", "sign", "e_mod", "_k2", "_lin", "_const", "_unit", "_pairs", "_inv_n", "_zeros")

    def __init__(self, nodes: int, n_inputs: int, centres: Sequence[float], width: float,
                 scale: Sequence[float] | None = None, gamma: float = 1.0, leakage: float = 0.0,
                 bound: float | None = None, literal_sign: bool = False,
                 e_modification: float = 0.0):
        if len(centres) != nodes:
            raise ValueError("one centre per node")
        self.nodes = nodes
        self.n_inputs = n_inputs
        self.centres = tuple(float(c) for c in centres)
        self.width = float(width)
        scale = tuple(scale) if scale is not None else (1.0,) * n_inputs
        if len(scale) != n_inputs:
            raise ValueError(f"scale must have {n_inputs} elements")
        self.inv_scale = tuple(1.0 / s for s in scale)
        self._unit = all(s == 1.0 for s in scale)
        self.gamma = float(gamma)
        self.leakage = float(leakage)
        self.e_mod = float(e_modification)
        self.bound = bound
        self.sign = -1.0 if literal_sign else 1.0
        k = 1.0 / (2.0 * self.width * self.width)
        self._k2 = k
        # exponent_j = -k (S2 - 2 c_j S1 + n c_j^2) = -k S2 + lin_j S1 + const_j
        self._lin = tuple(2.0 * k * c for c in self.centres)
        self._const = tuple(-k * n_inputs * c * c for c in self.centres)
        self._pairs = tuple(zip(self._lin, self._const))
        self._inv_n = 1.0 / n_inputs
        self._zeros = (0.0,) * nodes

    @classmethod
    def from_config(cls, cfg) -> "RbfNetwork":
        """Build from an :class:`offboard.config.RbfConfig` (or the literal-sign flag's owner)."""
        return cls(cfg.nodes, cfg.input_dim, cfg.centres(), cfg.width, cfg.expanded_scale(),
                   cfg.gamma, cfg.leakage, cfg.weight_bound, e_modification=cfg.e_modification)

    def zero_weights(self) -> Weights:
        z = (0.0,) * self.nodes
        return (z, z, z)

    def basis(self, z: Sequence[float]) -> tuple[float, ...]:
        """phi(z), length ``nodes``."""
        if not self._unit:
            z = list(map(mul, z, self.inv_scale))
        s1 = sum(z)
        h = math.hypot(*z)      # C-level sum of squares (correctly rounded)
        s2 = h * h
        # the largest exponent over any centre c is -k (S2 - S1^2 / n); below -746 every
        # exp() is exactly 0.0 in double precision, so skip evaluating them
        if self._k2 * (s2 - s1 * s1 * self._inv_n) > 746.0:
            return self._zeros
        base = -self._k2 * s2
        exp = math.exp
        return tuple([exp(base + a * s1 + b) for a, b in self._pairs])

    def basis_jacobian(self, z: Sequence[float]) -> list[list[float]]:
        """d phi_j / d z_i (nodes x n_inputs), closed form."""
        phi = self.basis(z)
        k2 = 2.0 * self._k2
        out = []
        for p, c in zip(phi, self.centres):
            out.append([-k2 * p * (zi * si - c) * si for zi, si in zip(z, self.inv_scale)])
        return out

    @staticmethod
    def output(w: Weights, phi: Sequence[float]) -> tuple[float, float, float]:
        """y = W^T phi."""
        return (sum(map(mul, w[0], phi)), sum(map(mul, w[1], phi)), sum(map(mul, w[2], phi)))

    def update(self, w: Weights, phi: Sequence[float], s: Sequence[float], dt: float) -> Weights:
        """One forward-Euler step of the adaptive law, with leakage and projection."""
        forget = self.leakage
        if self.e_mod != 0.0:
            forget += self.e_mod * math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
        if self.gamma == 0.0 or (phi is self._zeros and forget == 0.0):
            return w                         # frozen, or every Gaussian underflowed
        g = self.gamma * dt * self.sign
        n = self.nodes
        c0, c1, c2 = w
        if forget != 0.0:
            decay = 1.0 - self.gamma * dt * forget
            if decay < 0.0:
                decay = 0.0
            c0 = map(mul, c0, repeat(decay, n))
            c1 = map(mul, c1, repeat(decay, n))
            c2 = map(mul, c2, repeat(decay, n))
        elif not any(phi):
            return w
        cols = (tuple(map(add, c0, map(mul, phi, repeat(g * s[0], n)))),
                tuple(map(add, c1, map(mul, phi, repeat(g * s[1], n)))),
                tuple(map(add, c2, map(mul, phi, repeat(g * s[2], n)))))
        if self.bound is not None:
            n2 = sum(map(mul, cols[0], cols[0])) + sum(map(mul, cols[1], cols[1])) \
                + sum(map(mul, cols[2], cols[2]))
            if n2 > self.bound * self.bound:
                f = self.bound / math.sqrt(n2)
                cols = tuple(tuple([wi * f for wi in col]) for col in cols)
        return cols  # type: ignore[return-value]

    @staticmethod
    def norm(w: Weights) -> float:
        """Frobenius norm |W|_F (Figs. 2-3 plot it)."""
        return math.sqrt(sum(sum(map(mul, col, col)) for col in w))
