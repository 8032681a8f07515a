"""Does a client stamp its setpoints with vehicle time? (sans-I/O; times are arguments)

``--lockstep`` waits, after publishing the position sample for simulation time t, for a
setpoint stamped ``time_boot_ms >= t``: that locks the simulation to a client that answers
each sample with the sample's own time_boot_ms (this project's daemon). A client that stamps
its own clock instead (MAVSDK stamps the time since it started) would release every wait at
once (the SITL then runs flat out, about 20x) or none (every wait times out).

The rule. A setpoint's ``time_boot_ms`` is vehicle time iff it lies in
``[now_ms - COM_OF_LOSS_T, now_ms]`` of the SITL's clock when it arrives: a client cannot
answer a sample from the future, and a setpoint answering a sample older than COM_OF_LOSS_T
is no proof of life anyway. A client (system id, component id) does not stamp vehicle
time once one of its setpoints is stamped later than the SITL's clock (no sample has that
time yet), or its last ``UNSTAMPED_AFTER`` consecutive setpoints were all older than the
window (a client that lags that far, or stamps 0, or a clock behind the SITL's); the verdict
stays for the rest of the run (a client clock that wanders into the window by chance does
not flip it back). Its setpoints fly the vehicle as always but do
not engage lockstep: the SITL runs at real time (or at ``--speed``), and says so once,
naming the client.
"""

from __future__ import annotations

UNSTAMPED_AFTER = 5


class StampCheck:
    def __init__(self):
        self._outside: dict[tuple[int, int], int] = {}   # consecutive out-of-window stamps
        self.unstamped: dict[tuple[int, int], tuple[int, int]] = {}   # client -> (stamp, now)
        self.notes: list[str] = []         # one line per verdict, for whoever runs the loop
        self.last_client: tuple[int, int] | None = None

    def observe(self, client: tuple[int, int], stamp_ms: int, now_ms: int, window_ms: float) -> None:
        """A valid setpoint from ``client`` stamped ``stamp_ms``, arriving at ``now_ms``."""
        self.last_client = client
        if client in self.unstamped:
            return
        if now_ms - window_ms <= stamp_ms <= now_ms:
            self._outside[client] = 0
            return
        n = self._outside.get(client, 0) + 1
        self._outside[client] = n
        if stamp_ms > now_ms or n >= UNSTAMPED_AFTER:
            self.unstamped[client] = (int(stamp_ms), int(now_ms))
            self.notes.append(
                f"lockstep: system {client[0]} component {client[1]} does not stamp vehicle "
                f"time (its setpoints' time_boot_ms {int(stamp_ms)} against the SITL's "
                f"{int(now_ms)} ms: outside [now - COM_OF_LOSS_T, now]): not "
                f"locked to its setpoints, running at the --speed given")

    def lockable(self) -> bool:
        """The last valid setpoint came from a client that stamps vehicle time."""
        return self.last_client not in self.unstamped
