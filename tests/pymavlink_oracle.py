"""pymavlink's own reading of a .tlog, the oracle the inspector's tests compare against.

``mavutil.mavlink_connection(path, dialect="common")`` + ``recv_match`` (the common dialect is
the one the project's codec uses). mavutil keeps its dialect in module globals and switches
``MAVLINK20`` in the process environment when it meets a MAVLink 2 frame; both are restored."""

from __future__ import annotations

import collections
from pathlib import Path

import pytest

MAV_AUTOPILOT_INVALID = 8


def pymavlink_reading(path: Path) -> dict:
    """``by_type`` and ``by_source`` ((type, "sys/comp")) counts, BAD_DATA apart; per source:
    ``autopilot_heartbeats`` (record times of heartbeats whose autopilot is not INVALID) and
    ``odometry_reset_counter`` ((record time, reset_counter) of each ODOMETRY); ``first_us`` and
    ``last_us``, the record times of the first and last message (microseconds)."""
    from pymavlink import mavutil
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MAVLINK20", "1")          # the v2 dialect module reads MAVLink 1 frames too
        mp.setattr(mavutil, "mavlink", mavutil.mavlink)
        mp.setattr(mavutil, "current_dialect", mavutil.current_dialect)
        conn = mavutil.mavlink_connection(str(path), dialect="common")
        out = {"by_type": collections.Counter(), "by_source": collections.Counter(),
               "bad_data": 0, "autopilot_heartbeats": collections.defaultdict(list),
               "odometry_reset_counter": collections.defaultdict(list), "first_us": None,
               "last_us": None}
        try:
            while (m := conn.recv_match(blocking=False)) is not None:
                name = m.get_type()
                if name == "BAD_DATA":
                    out["bad_data"] += 1
                    continue
                t_us = round(m._timestamp * 1e6)
                if out["first_us"] is None:
                    out["first_us"] = t_us
                out["last_us"] = t_us
                src = (m.get_srcSystem(), m.get_srcComponent())
                out["by_type"][name] += 1
                out["by_source"][(name, f"{src[0]}/{src[1]}")] += 1
                if name == "HEARTBEAT" and m.autopilot != MAV_AUTOPILOT_INVALID:
                    out["autopilot_heartbeats"][src].append(t_us)
                elif name == "ODOMETRY":
                    out["odometry_reset_counter"][src].append((t_us, m.reset_counter))
        finally:
            conn.close()
    return out
