"""External disturbances d = (d_x, d_y, d_z, d_phi, d_theta, d_psi), accelerations.

The sum of the enabled models of ``scenario.disturbance``, multiplied by its ``scale``:
the paper's sinusoids (d_xyz = 0.1 sin(t), d_att = 0.1 sin(0.5 t)), a constant wind, and
seeded first-order Gauss-Markov gusts on the translational axes. Evaluated once per plant
step and held over it (zero-order hold, like the control input).
"""

from __future__ import annotations

import math

import numpy as np


class Disturbance:
    """Disturbance source for one run; ``at(k, t)`` is deterministic in (config, k)."""

    _CHUNK = 4096

    def __init__(self, cfg, dt: float):
        self.scale = cfg.scale
        self.sin = cfg.sinusoid
        self.wind = tuple(cfg.wind_m_s2)
        self.gusts = cfg.gusts
        self.dt = dt
        self._zero = (0.0,) * 6
        self._active = self.scale != 0.0 and (
            self.sin is not None or any(self.wind) or self.gusts is not None)
        if self.gusts is not None:
            self._rng = np.random.default_rng(self.gusts.seed)
            self._a = math.exp(-dt / self.gusts.tau_s)
            self._b = math.sqrt(1.0 - self._a * self._a)
            self._std = np.asarray(self.gusts.std_m_s2, dtype=float)
            self._state = self._std * self._rng.standard_normal(3)
            self._buf = None
            self._k0 = 0
            self._fill(0)

    def _fill(self, k: int) -> None:
        # gusts are generated in fixed chunks, so any k sequence gives the same values
        n = self._CHUNK
        w = self._rng.standard_normal((n, 3)) * self._std * self._b
        out = np.empty((n, 3))
        g = self._state
        a = self._a
        for i in range(n):
            g = a * g + w[i]
            out[i] = g
        self._state = g
        self._buf = out.tolist()
        self._k0 = k

    @property
    def active(self) -> bool:
        return self._active

    def table(self, n: int) -> list:
        """[at(k, k dt) for k in range(n)], vectorised (the same values to the last bit is not
        promised: numpy's sin may differ from math.sin by an ulp)."""
        if not self._active:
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

    def gust_rows(self, k0: int, n: int) -> np.ndarray:
        """Gust samples of steps k0 .. k0 + n - 1 as an (n, 3) array (within one chunk)."""
        self.at_gust(k0)
        i = k0 - self._k0
        return np.array(self._buf[i:i + n])

    def at_gust(self, k: int) -> tuple:
        while k >= self._k0 + self._CHUNK:
            self._fill(self._k0 + self._CHUNK)
        if k < self._k0:
            raise ValueError("gust samples are produced forward only")
        return self._buf[k - self._k0]

    def at(self, k: int, t: float) -> tuple:
        """The disturbance held over plant step k (time t = k dt)."""
        if not self._active:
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
