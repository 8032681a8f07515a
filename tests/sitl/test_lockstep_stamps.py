"""--lockstep with a client that does not stamp vehicle time (MAVSDK stamps its own clock):
not locked to it, the SITL runs at the --speed given and says so once, naming the client
(plant_sitl/lockstep.py)."""
from __future__ import annotations

import time

from plant_sitl.lockstep import UNSTAMPED_AFTER, StampCheck

from .harness import Harness
from .udp_client import Client, SitlProcess


def test_the_stamp_rule():
    s = StampCheck()
    daemon, mavsdk, zero = (245, 191), (245, 190), (1, 2)
    for now in range(5000, 9000, 20):
        s.observe(daemon, now - 20, now, 1000.0)           # answers the last sample
        s.observe(zero, 0, now, 1000.0)                   # stamps nothing (0)
        assert s.lockable() is not (zero in s.unstamped)
    behind = (245, 1)
    for i in range(UNSTAMPED_AFTER - 1):
        s.observe(behind, 7000 + i, 9000 + i, 1000.0)     # a clock 2 s behind the SITL's
    assert behind not in s.unstamped and not s.notes[1:]  # not yet: 4 in a row
    s.observe(behind, 7004, 9004, 1000.0)
    assert behind in s.unstamped
    s.observe(mavsdk, 123460, 9004, 1000.0)               # its own clock, ahead: at once
    assert s.unstamped[mavsdk] == (123460, 9004) and not s.lockable()
    s.observe(mavsdk, 9004, 9004, 1000.0)                 # wanders into the window: stays judged
    assert mavsdk in s.unstamped and not s.lockable()
    s.observe(daemon, 9000, 9004, 1000.0)
    assert s.lockable() and daemon not in s.unstamped and zero in s.unstamped
    assert len(s.notes) == 3                               # once per client
    assert "system 245 component 190" in s.notes[2] and "123460" in s.notes[2]


def test_server_locks_to_a_vehicle_stamping_client_only():
    h = Harness()
    h.run(1.0, each=lambda h: h.attitude(0.0))             # stamped with the vehicle's time
    assert h.srv.lockstep_engaged() and not h.srv.stamps.notes
    h.run(1.2, each=lambda h: h.attitude(0.0, stamp=h.ms + 600_000))   # its own clock
    assert not h.srv.lockstep_engaged()
    (note,) = h.srv.stamps.notes
    assert "system 245 component 191 does not stamp vehicle time" in note
    assert h.srv.metrics()["lockstep_unstamped_clients"]["245/191"]["stamp_ms"] > 600_000
    assert h.srv.ap.signal_fresh(h.t)                     # its setpoints still count


def test_lockstep_with_an_own_clock_client_runs_at_real_time_and_says_so_once():
    p = SitlProcess("--lockstep")
    c = Client(p.ports[1], p.offboard_local)
    t_client0 = time.monotonic()
    try:
        c.until(lambda c: c.t >= 0.2, what="sim 0.2 s")
        wall0 = time.monotonic()
        next_sp = wall0
        sim0 = None
        while time.monotonic() - wall0 < 3.5:
            if sim0 is None and time.monotonic() - wall0 >= 0.5:
                sim0, wall_a = c.t, time.monotonic()
            c.pump(timeout=0.005)
            if time.monotonic() >= next_sp:                  # 50 Hz, MAVSDK-style stamps
                next_sp += 0.02
                own_ms = int((time.monotonic() - t_client0) * 1000) + 3_600_000
                c.send(c.conn.mav.set_attitude_target_encode(
                    own_ms, 1, 1, 0b111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0))
        sim1, wall1 = c.t, time.monotonic()
    finally:
        rc = p.stop()
    assert rc == 0, p.err
    speed = (sim1 - sim0) / (wall1 - wall_a)
    assert 0.5 < speed < 1.6, speed                       # not flat out (about 20x before)
    notes = [line for line in p.err.splitlines() if "does not stamp vehicle time" in line]
    assert len(notes) == 1 and "system 245 component 191" in notes[0], p.err
