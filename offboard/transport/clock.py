"""Injectable clocks. Library code never calls ``time.time()``: it asks a :class:`Clock`.

``now()`` is monotonic seconds (float). ``wall_us()`` is microseconds since the Unix epoch,
used only to stamp records (.tlog) so pymavlink's tools can read them.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def wall_us(self) -> int: ...


class MonotonicClock:
    """The real clock: ``time.monotonic()``, with the epoch offset taken once at start."""

    def __init__(self) -> None:
        self._mono0 = time.monotonic()
        self._wall0_us = time.time_ns() // 1000

    def now(self) -> float:
        return time.monotonic()

    def wall_us(self) -> int:
        return self._wall0_us + int(round((time.monotonic() - self._mono0) * 1e6))

