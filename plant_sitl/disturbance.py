"""External disturbances d = (d_x, d_y, d_z, d_phi, d_theta, d_psi), accelerations.

The sum of the enabled models of ``scenario.disturbance``, multiplied by its ``scale``:
the paper's sinusoids (d_xyz = 0.1 sin(t), d_att = 0.1 sin(0.5 t)), a constant wind, and
seeded first-order Gauss-Markov gusts on the translational axes. Evaluated once per plant
step and held over it (zero-order hold, like the control input).
"""

from __future__ import annotations

import math

import numpy as np


def gauss_markov(a, g, w, out):
    """The gusts' first-order Gauss-Markov recursion, per axis: out[i] = a out[i-1] + w[i] for
    the rows of the white-noise block w (n rows of 3), from out[-1] = g (3 values), which is
    left holding out[n-1]. On lists (CPython indexes them fastest) or arrays (the batched
    simulator compiles it, offline_sim.kernel.gusts): the same products and sums either way."""
    g0 = g[0]
    g1 = g[1]
    g2 = g[2]
    for i in range(len(w)):
        wi = w[i]
        g0 = a * g0 + wi[0]
        g1 = a * g1 + wi[1]
        g2 = a * g2 + wi[2]
        oi = out[i]
        oi[0] = g0
        oi[1] = g1
        oi[2] = g2
    g[0] = g0
    g[1] = g1
    g[2] = g2


class Disturbance:
    """Disturbance source for one run; ``at(k, t)`` is deterministic in (config, k).
    ``recursion``: the gusts' :func:`gauss_markov`, or its compiled form (the batch's)."""

    _CHUNK = 4096

    def __init__(self, cfg, dt: float, recursion=gauss_markov):
        self.scale = cfg.scale
        self.sin = cfg.sinusoid
        self.wind = tuple(cfg.wind_m_s2)
        self.gusts = cfg.gusts
        self.dt = dt
        self._zero = (0.0,) * 6
        self.active = self.scale != 0.0 and (
            self.sin is not None or any(self.wind) or self.gusts is not None)
        if self.gusts is not None:
            self._rng = np.random.default_rng(self.gusts.seed)
            self._a = math.exp(-dt / self.gusts.tau_s)
            self._b = math.sqrt(1.0 - self._a * self._a)
            self._std = np.asarray(self.gusts.std_m_s2, dtype=float)
            self._state = self._std * self._rng.standard_normal(3)
            self._recursion = recursion
            self._buf = None
            self._k0 = -self._CHUNK          # the first at_gust fills the chunk from step 0

    def _fill(self, k: int) -> None:
        # gusts are generated in fixed chunks, so any k sequence gives the same values
        n = self._CHUNK
        w = self._rng.standard_normal((n, 3)) * self._std * self._b
        if self._recursion is gauss_markov:          # CPython: on lists
            g = self._state.tolist()
            out = [[0.0, 0.0, 0.0] for _ in range(n)]
            gauss_markov(self._a, g, w.tolist(), out)
            self._state = np.array(g)
            self._rows = None
            self._buf = out
        else:                                        # compiled: on arrays
            out = np.empty((n, 3))
            self._recursion(self._a, self._state, w, out)
            self._rows = out
            self._buf = None                         # at_gust makes the lists on demand
        self._k0 = k

    def table(self, n: int) -> list:
        """[at(k, k dt) for k in range(n)], vectorised (the same values to the last bit is not
        promised: numpy's sin may differ from math.sin by an ulp)."""
        if not self.active:
            return [self._zero] * n
        return list(map(tuple, self.rows(0, n).tolist()))

    def rows(self, k0: int, n: int, gusts: bool = True) -> np.ndarray:
        """Steps k0 .. k0 + n - 1 of the disturbance as an (n, 6) array, vectorised (``gusts``:
        with the gusts, which are produced forward only)."""
        t = (k0 + np.arange(n)) * self.dt
        d = np.zeros((n, 6))
        d[:, 0:3] = self.wind
        s = self.sin
        if s is not None:
            d[:, 0:3] += np.outer(np.sin(s.pos_freq_rad_s * t), s.pos_amp_m_s2)
            d[:, 3:6] = np.outer(np.sin(s.att_freq_rad_s * t), s.att_amp_rad_s2)
        if gusts and self.gusts is not None:
            d[:, 0:3] += np.array([self.at_gust(k) for k in range(k0, k0 + n)]).reshape(n, 3)
        d *= self.scale
        return d

    def _index(self, k: int) -> int:
        """Row of step k in the current chunk, after filling the chunks up to k's."""
        while k >= self._k0 + self._CHUNK:
            self._fill(self._k0 + self._CHUNK)
        if k < self._k0:
            raise ValueError("gust samples are produced forward only")
        return k - self._k0

    def gust_rows(self, k0: int, n: int) -> np.ndarray:
        """Gust samples of steps k0 .. k0 + n - 1 as an (n, 3) array (within one chunk)."""
        i = self._index(k0)
        if self._rows is None:
            self._rows = np.array(self._buf)
        return self._rows[i:i + n]

    def at_gust(self, k: int) -> list:
        i = k - self._k0
        if 0 <= i < self._CHUNK and self._buf is not None:
            return self._buf[i]
        i = self._index(k)
        if self._buf is None:
            self._buf = self._rows.tolist()
        return self._buf[i]

    def at(self, k: int, t: float) -> tuple:
        """The disturbance held over plant step k (time t = k dt)."""
        if not self.active:
            return self._zero
        sc = self.scale
        dx, dy, dz = self.wind
        dp = dq = dr = 0.0
        s = self.sin
        if s is not None:
            a = math.sin(s.pos_freq_rad_s * t)
            b = math.sin(s.att_freq_rad_s * t)
            dx += s.pos_amp_m_s2[0] * a
            dy += s.pos_amp_m_s2[1] * a
            dz += s.pos_amp_m_s2[2] * a
            dp = s.att_amp_rad_s2[0] * b
            dq = s.att_amp_rad_s2[1] * b
            dr = s.att_amp_rad_s2[2] * b
        if self.gusts is not None:
            gx, gy, gz = self.at_gust(k)
            dx += gx
            dy += gy
            dz += gz
        return (sc * dx, sc * dy, sc * dz, sc * dp, sc * dq, sc * dr)
