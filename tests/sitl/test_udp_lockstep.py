"""--lockstep over UDP: the SITL waits for the setpoint answering each position sample, so two
runs with the same (deterministic) client repeat bit for bit - as long as every wait is
answered within the 200 ms wall-clock cap (a loaded machine can stall the client longer; the
SITL then runs on, as specified, and the runs part from that sample on)."""
import json

import numpy as np

from .udp_client import Client, SitlProcess, hover

T_ARM = 5.0
T_END = 7.9
KEYS = ("t_s", "time_boot_ms", "pos_ned_m", "vel_ned_m_s", "q_ned_frd", "armed", "nav_state")


def _session(tmp):
    p = SitlProcess("--lockstep", "--speed", "4", log_dir=tmp)
    c = Client(p.ports[1], p.offboard_local)
    done = {"armed": False}

    def commands(c, lpn):
        # commands ride ahead of the setpoint that releases the SITL: deterministic arrival
        if lpn.time_boot_ms >= T_ARM * 1000 and not done["armed"]:
            c.arm()
            c.set_mode(6, 0, base=129)
            done["armed"] = True
    try:
        # stream from boot: any lag of this client at the start is caught up long before the
        # arming at 5 s (the vehicle sits still on the ground until then)
        c.until(lambda c: c.t >= 0.3, what="sim 0.3 s")
        c.before_setpoint.append(commands)
        c.stream = hover(1.5)
        c.until(lambda c: c.lpn is not None and c.lpn.time_boot_ms >= 8000, wall_timeout=60,
                what="sim 8 s")
    finally:
        rc = p.stop()
    assert rc == 0, p.err
    timing = json.loads((tmp / "sitl_metrics.json").read_text())["timing"]
    # the first unanswered wait after the arming (before it the vehicle sits still)
    late = [t for t in timing["lockstep_timeout_sim_s"] if T_ARM - 0.05 <= t <= T_END]
    return np.load(tmp / "truth.npz"), (min(late) if late else T_END)


def _pair(tmp):
    a, ea = _session(tmp / "a")
    b, eb = _session(tmp / "b")
    return a, b, min(ea, eb)


def test_lockstep_runs_repeat_bit_for_bit(tmp_path):
    a, b, t_end = _pair(tmp_path / "1")
    if t_end < T_END:
        # a wait timed out on this loaded machine (the client stalled > 200 ms): one more pair
        a, b, t_end = _pair(tmp_path / "2")
    assert t_end - T_ARM >= 2.0, f"lockstep waits timed out at {t_end:.2f} s in both pairs"
    ka = a["t_s"] >= 5.5
    assert a["armed"][ka & (a["t_s"] <= t_end)].all() and not a["armed"][a["t_s"] < 4.9].any()
    assert (-a["pos_ned_m"][(a["t_s"] > 6.5) & (a["t_s"] <= t_end), 2]).max() > 0.3   # it flew
    for key in KEYS:
        ma = a["t_s"] < t_end
        mb = b["t_s"] < t_end
        np.testing.assert_array_equal(a[key][ma], b[key][mb], err_msg=key)
