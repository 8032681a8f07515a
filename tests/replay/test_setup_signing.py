"""SETUP_SIGNING from the daemon side (sans-I/O): refused while armed, installed and confirmed
by a signed heartbeat when disarmed, and a vehicle that never signs reported."""

from __future__ import annotations

from offboard.signing import InstallExit, SigningInstaller
from offboard.transport.codec import MavCodec, signing_key_from_passphrase

KEY = signing_key_from_passphrase("install me")
NOW_US = 1_765_000_000_000_000


class FakeVehicle:
    """Heartbeats at 1 Hz; installs a key from SETUP_SIGNING (unless armed or ``ignore``)."""

    def __init__(self, armed=False, ignore=False, arm_at=None):
        self.codec = MavCodec(1, 1)
        self.armed = armed
        self.ignore = ignore
        self.arm_at = arm_at
        self.keys = []

    def heartbeat(self, now):
        if self.arm_at is not None and now >= self.arm_at:
            self.armed = True
        base = 1 | (128 if self.armed else 0)
        return self.codec.encode(self.codec.mav.heartbeat_encode(2, 12, base, 0x60000, 4 if self.armed else 3, 3))

    def receive(self, data):
        for m in self.codec.decode(data):
            if m.get_type() == "SETUP_SIGNING" and not self.armed and not self.ignore:
                self.keys.append(bytes(m.secret_key))
                self.codec.setup_signing(bytes(m.secret_key), now_us=NOW_US, require_signing=True)


def fly(vehicle, inst, t_end=20.0, period=0.5):
    """Alternate vehicle heartbeats (every ``period`` s) and the installer's timers."""
    for d in inst.start(0.0):
        vehicle.receive(d)
    t = 0.0
    while not inst.done and t < t_end:
        t += period
        dl = inst.next_deadline()
        while dl is not None and dl <= t and not inst.done:
            for d in inst.on_timer(dl):
                vehicle.receive(d)
            dl = inst.next_deadline()
        if inst.done:
            break
        for d in inst.on_datagram(vehicle.heartbeat(t), t):
            vehicle.receive(d)
    return t


def test_refused_while_armed():
    v = FakeVehicle(armed=True)
    inst = SigningInstaller(KEY, now_us=NOW_US)
    fly(v, inst)
    assert inst.exit_code == InstallExit.ARMED and "armed" in inst.reason
    assert inst.sent_setup == 0 and v.keys == []


def test_installed_and_confirmed_when_disarmed():
    v = FakeVehicle()
    inst = SigningInstaller(KEY, now_us=NOW_US)
    fly(v, inst)
    assert inst.exit_code == InstallExit.OK, inst.reason
    assert v.keys and all(k == KEY for k in v.keys)
    assert inst.codec.signing                       # our frames are signed from then on


def test_vehicle_that_never_signs_is_reported():
    v = FakeVehicle(ignore=True)
    inst = SigningInstaller(KEY, now_us=NOW_US, verify_timeout_s=3.0)
    t = fly(v, inst)
    assert inst.exit_code == InstallExit.FAILED and "unsigned" in inst.reason
    assert inst.sent_setup == 3 and 3.0 <= t <= 4.0


def test_no_heartbeat_times_out():
    inst = SigningInstaller(KEY, now_us=NOW_US, heartbeat_timeout_s=2.0)
    inst.start(0.0)
    assert inst.next_deadline() == 1.0             # our own heartbeat first
    inst.on_timer(1.0)
    inst.on_timer(2.0)
    assert inst.exit_code == InstallExit.FAILED and "no autopilot heartbeat" in inst.reason


def test_arming_during_installation_stops_it():
    v = FakeVehicle(ignore=True, arm_at=0.9)
    inst = SigningInstaller(KEY, now_us=NOW_US, repeat_interval_s=1.0)
    fly(v, inst)
    assert inst.exit_code == InstallExit.ARMED and "during the installation" in inst.reason
    assert inst.sent_setup == 1


def test_cli_over_udp_refuses_an_armed_vehicle(tmp_path, capsys):
    """offboard setup-signing against an armed vehicle on loopback UDP: exit 3, no key sent."""
    import socket
    import threading

    from offboard import cli
    from offboard.transport.endpoint import free_udp_port
    port = free_udp_port()
    key = tmp_path / "key"
    key.write_text("install me\n")
    seen = []
    stop = threading.Event()

    def vehicle():
        v = FakeVehicle(armed=True)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.05)
        try:
            while not stop.is_set():
                s.sendto(v.heartbeat(0.0), ("127.0.0.1", port))
                try:
                    data, _ = s.recvfrom(4096)
                    seen.extend(m.get_type() for m in v.codec.decode(data))
                except socket.timeout:
                    pass
                stop.wait(0.2)
        finally:
            s.close()

    th = threading.Thread(target=vehicle, daemon=True)
    th.start()
    try:
        rc = cli.main(["setup-signing", "--connect", f"udpin:127.0.0.1:{port}",
                       "--signing-key", str(key), "--timeout", "5"])
    finally:
        stop.set()
        th.join(5)
    assert rc == InstallExit.ARMED
    assert "armed: SETUP_SIGNING refused" in capsys.readouterr().err
    assert "SETUP_SIGNING" not in seen
