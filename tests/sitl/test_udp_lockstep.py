"""--lockstep over UDP: the SITL waits for the setpoint answering each position sample, so two
runs with the same (deterministic) client repeat bit for bit."""
import numpy as np

from .udp_client import Client, SitlProcess, hover


def _session(tmp):
    p = SitlProcess("--lockstep", "--speed", "4", log_dir=tmp)
    c = Client(p.ports[1], p.offboard_local)
    done = {"armed": False}

    def commands(c, lpn):
        # commands ride ahead of the setpoint that releases the SITL: deterministic arrival
        if lpn.time_boot_ms >= 5000 and not done["armed"]:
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
    return np.load(tmp / "truth.npz"), p.out


def test_lockstep_runs_repeat_bit_for_bit(tmp_path):
    a, out_a = _session(tmp_path / "a")
    b, out_b = _session(tmp_path / "b")
    for out in (out_a, out_b):
        assert "lockstep_waits=" in out and "rebases=0" in out, out
    t_end = 7.9
    ka = a["t_s"] >= 5.5
    assert a["armed"][ka & (a["t_s"] <= t_end)].all() and not a["armed"][a["t_s"] < 4.9].any()
    assert (-a["pos_ned_m"][(a["t_s"] > 7.0) & (a["t_s"] <= t_end), 2]).max() > 0.5
    for key in ("t_s", "time_boot_ms", "pos_ned_m", "vel_ned_m_s", "q_ned_frd", "armed", "nav_state"):
        ma = a["t_s"] <= t_end
        mb = b["t_s"] <= t_end
        np.testing.assert_array_equal(a[key][ma], b[key][mb], err_msg=key)
