"""The daemon's log lines on the console (``offboard run`` / ``offboard demo``).

Each line carries two stamps, named in a header printed before the first line: the daemon's
clock (wall seconds since the start) and the vehicle's (the ``time_boot_ms`` of the last
position sample, in seconds). They differ in lockstep, where the vehicle's time runs many
times faster than the wall's, and when the vehicle's clock starts before the daemon.

Repeated identical lines (same level and text, one after the other) are printed once, with
their count and the stamp of the last: ``ack SET_MESSAGE_INTERVAL: ACCEPTED (x16, last at
0.038 s wall)``. To know a line is not repeated the printer holds it until a different line
comes, the flight ends (:meth:`LogPrinter.flush`), or ``hold_s`` of wall time pass (a timer
on the running event loop, if there is one: live, nothing is held for long).
"""

from __future__ import annotations

import asyncio
import sys
from typing import Optional, TextIO

HEADER = ("[  wall s |  vehicle s] (wall: the daemon's clock since its start; vehicle: "
          "time_boot_ms of the last position sample)")


def stamp(wall_s: float, vehicle_ms: Optional[int]) -> str:
    v = f"{vehicle_ms / 1000.0:10.3f}" if vehicle_ms is not None else f"{'-':>10s}"
    return f"[{wall_s:8.3f} | {v}]"


class LogPrinter:
    """``printer(now, level, text, vehicle_ms)`` per log line; ``flush()`` at the end."""

    def __init__(self, file: Optional[TextIO] = None, hold_s: float = 0.25):
        self.file = file
        self.hold_s = hold_s
        self.t0: Optional[float] = None
        self._held: Optional[list] = None   # [first stamp, level, text, count, last wall s]
        self._timer = None
        self._header_done = False

    def __call__(self, now: float, level: str, text: str, vehicle_ms: Optional[int] = None) -> None:
        if self.t0 is None:
            self.t0 = now
        rel = now - self.t0
        h = self._held
        if h is not None and h[1] == level and h[2] == text:
            h[3] += 1
            h[4] = rel
            return
        self.flush()
        self._held = [stamp(rel, vehicle_ms), level, text, 1, rel]
        self._arm_timer()

    def _arm_timer(self) -> None:
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return                      # no event loop: held until the next line or flush()
        if self._timer is not None:
            self._timer.cancel()
        self._timer = loop.call_later(self.hold_s, self.flush)

    def flush(self) -> None:
        """Print the held line (with its repeat count) now."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        h, self._held = self._held, None
        if h is None:
            return
        f = self.file if self.file is not None else sys.stdout
        if not self._header_done:
            print(HEADER, file=f)
            self._header_done = True
        st, level, text, n, last = h
        more = f" (x{n}, last at {last:.3f} s wall)" if n > 1 else ""
        print(f"{st} {level:10s} {text}{more}", file=f, flush=True)
