"""The simulation clock: an integer count of plant steps. Every timestamp the SITL puts on the
wire (time_boot_ms, time_usec, TIMESYNC ns) and every timeout it applies derive from it, so a
run at ``--speed K`` or in lockstep behaves as at real time, only faster or slower."""

from __future__ import annotations

import math


class SimClock:
    """Simulation time since boot, advanced one plant step at a time."""

    def __init__(self, plant_rate_hz: float):
        if plant_rate_hz <= 0:
            raise ValueError("plant_rate_hz must be > 0")
        self.rate_hz = float(plant_rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.dt_us = max(1, int(round(1e6 / self.rate_hz)))
        self._exact = abs(self.dt_us - 1e6 / self.rate_hz) < 1e-9
        self.k = 0

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    @property
    def t_us(self) -> int:
        if self._exact:
            return self.k * self.dt_us
        return int(round(self.k * 1e6 / self.rate_hz))

    @property
    def time_boot_ms(self) -> int:
        return self.t_us // 1000

    def first_step_at_or_after_us(self, t_us) -> float:
        """The smallest step count k >= the current one at which ``t_us`` has been reached
        (math.inf for t_us = inf), so a caller can compare step counts instead of times."""
        if t_us == math.inf:
            return math.inf
        if self._exact:
            return max(self.k, -(-int(t_us) // self.dt_us))
        k = max(self.k, int(t_us * self.rate_hz / 1e6) - 1)
        while int(round(k * 1e6 / self.rate_hz)) < t_us:
            k += 1
        return k

    def first_step_where(self, near_s: float, reached) -> float:
        """The smallest step count k >= the current one with ``reached(k)`` (a condition that
        stays true once true), searched from about ``near_s`` seconds; math.inf if near_s is."""
        if near_s == math.inf:
            return math.inf
        k0 = self.k
        j = max(k0, int(near_s * self.rate_hz) - 1) if near_s > -math.inf else k0
        while not reached(j):
            j += 1
        while j > k0 and reached(j - 1):
            j -= 1
        return j
