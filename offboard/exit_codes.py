"""The exit codes of ``offboard`` commands: one table, the source of ``offboard --help``'s
and the README's. The daemon's core ends a flight with one of the flight codes
(:class:`ExitCode`, re-exported by :mod:`offboard.daemon`); ``offboard.cli.main`` adds the
usage/environment error (2), the interrupt before a flight (130) and a closed pipe (141)."""

from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    OK = 0             # landed and disarmed
    FAILED = 1         # a phase timed out or the vehicle did something unexpected
    USAGE = 2          # bad config or input, port in use, missing file or device (nothing written)
    BREACH = 3         # max altitude or geofence: left OFFBOARD for the configured action
    LINK_LOST = 4      # the autopilot's heartbeat stopped
    MODE_TAKEN = 5     # someone else switched the vehicle out of OFFBOARD
    REFUSED = 6        # OFFBOARD or arming refused until the deadline
    SIGNAL = 7         # SIGINT/SIGTERM in flight: left OFFBOARD for the configured action
    INTERRUPTED = 130  # Ctrl-C outside a flight (a command stopped before it finished)
    BROKEN_PIPE = 141  # the reader of the output went away (offboard ... | head)


MEANING = {
    ExitCode.OK: "success; a flight: landed and disarmed",
    ExitCode.FAILED: "failure: a phase timed out, the vehicle did something unexpected, a "
                     "replay differed",
    ExitCode.USAGE: "usage or environment error: bad config or argument, port in use, missing "
                    "file or serial device (one line, nothing written)",
    ExitCode.BREACH: "max altitude or geofence breached: left OFFBOARD for safety.breach_action",
    ExitCode.LINK_LOST: "link lost: the autopilot's heartbeat stopped",
    ExitCode.MODE_TAKEN: "someone else switched the vehicle out of OFFBOARD",
    ExitCode.REFUSED: "OFFBOARD or arming refused until the deadline",
    ExitCode.SIGNAL: "SIGINT/SIGTERM in flight: left OFFBOARD for safety.signal_action, landed",
    ExitCode.INTERRUPTED: "interrupted (Ctrl-C) outside a flight",
    ExitCode.BROKEN_PIPE: "the reader of the output went away (e.g. piped into head)",
}


def table(indent: str = "  ") -> str:
    """The exit codes, one line each (for --help epilogs)."""
    return "\n".join(f"{indent}{int(c):>3}  {MEANING[c]}" for c in ExitCode)
