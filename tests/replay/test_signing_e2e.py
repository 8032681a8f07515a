"""MAVLink 2 signing end to end, over loopback UDP with the real plant-sitl process:

* the signed daemon flies the demo against a SITL that requires signing, every frame of both
  directions signed;
* an unsigned peer (and a peer with the wrong key) cannot arm, change the mode, steer or set a
  parameter: its frames are dropped and counted, while RADIO_STATUS, ADSB_VEHICLE and COLLISION
  pass unsigned (as PX4 does); the same command signed with the key is obeyed;
* the daemon's core, holding a key, ignores an unsigned or wrongly signed autopilot."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from offboard.commands.demo import Sitl as DemoSitl, sitl_command
from offboard.config import load_config
from offboard.logtools import Record, scan_tlog
from offboard.transport.codec import MavCodec, signing_key_from_passphrase
from offboard.transport.endpoint import free_udp_ports

REPO = Path(__file__).resolve().parents[2]
PASS = "e2e signing passphrase"
KEY = signing_key_from_passphrase(PASS)
WRONG = signing_key_from_passphrase("some other passphrase")
NOW_US = int(time.time() * 1e6)


def keyfile(tmp_path) -> Path:
    f = tmp_path / "mavlink.key"
    f.write_text(PASS + "\n")
    return f


def signed_bit(packet: bytes) -> bool:
    return packet[0] == 0xFD and bool(packet[2] & 0x01)


def test_signed_daemon_flies_a_sitl_that_requires_signing(tmp_path):
    sys.path.insert(0, str(REPO / "tests" / "data"))
    try:
        import make_recordings as mk
    finally:
        sys.path.pop(0)
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "offboard.cli", "demo", "--out", str(run), "--no-plots", "--quiet",
           "--signing-key", str(keyfile(tmp_path)), "--require-signing"]
    for ov in mk.COMMON + mk.SCENARIOS["hover"]:
        cmd += ["--set", ov]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stdout + r.stderr
    sm = json.loads((run / "sitl_metrics.json").read_text())
    link = sm["links"]["offboard"]
    assert link["unsigned_rejected"] == 0 and link["bad_signature"] == 0
    assert link["frames_ok"] > 500
    assert sm["autopilot"]["arm_accepted"] == 1 and sm["autopilot"]["setpoints_ok"] > 300
    recs = [it for it in scan_tlog((run / "flight.tlog").read_bytes()) if isinstance(it, Record)]
    assert len(recs) > 500 and all(signed_bit(r.packet) for r in recs)
    dm = json.loads((run / "metrics.json").read_text())["daemon"]
    assert dm["exit_code"] == 0 and dm["link"]["bad_signature"] == 0


class Sitl:
    def __init__(self, tmp_path, key_file):
        self.a, self.b, self.c, self.d = free_udp_ports(4)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.b))
        self.sock.settimeout(0.05)
        self.log_dir = tmp_path / "sitl"
        cmd = sitl_command(REPO / "configs" / "flight.yaml", [], (self.a, self.b, self.c, self.d),
                           self.log_dir, speed=1.0, signing_key=key_file, require_signing=True)
        self.proc = DemoSitl(cmd, tmp_path / "sitl.log")
        self.proc.start()
        self.rx = MavCodec(245, 191)
        self.rx.setup_signing(KEY, now_us=NOW_US, require_signing=True)

    def send(self, frame: bytes) -> None:
        self.sock.sendto(frame, ("127.0.0.1", self.a))

    def collect(self, seconds: float) -> list:
        out = []
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            try:
                data, _ = self.sock.recvfrom(4096)
            except socket.timeout:
                continue
            out.extend(self.rx.decode(data))
        return out

    def stop(self) -> dict:
        self.proc.stop()
        self.sock.close()
        return json.loads((self.log_dir / "sitl_metrics.json").read_text())


def attack(c: MavCodec, n_setpoints: int = 20) -> list[bytes]:
    m = c.mav
    frames = [c.encode(m.heartbeat_encode(18, 8, 0, 0, 4)),
              c.encode(m.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
              c.encode(m.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)),
              c.encode(m.set_mode_encode(1, 1, 0x00060000)),
              c.encode(m.param_set_encode(1, 1, b"COM_OF_LOSS_T", 60.0, 9))]
    frames += [c.encode(m.set_attitude_target_encode(i, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.9))
               for i in range(n_setpoints)]
    return frames


def exempt(c: MavCodec) -> list[bytes]:
    m = c.mav
    return [c.encode(m.radio_status_encode(200, 180, 90, 10, 10, 0, 0)),
            c.encode(m.adsb_vehicle_encode(0xABCDEF, 473977420, 85455940, 0, 500000, 0, 0, 0,
                                           b"INTRUDER", 0, 1, 0, 0)),
            c.encode(m.collision_encode(0, 0xABCDEF, 1, 1, 10.0, 20.0, 5.0))]


def test_unsigned_or_wrong_key_peer_cannot_arm_mode_steer_or_set_params(tmp_path):
    sitl = Sitl(tmp_path, keyfile(tmp_path))
    try:
        boot = sitl.collect(1.0)                               # the SITL's frames verify with the key
        hbs = [m for m in boot if m.get_type() == "HEARTBEAT"]
        assert hbs and all(m._signed for m in boot)
        mode0 = hbs[-1].custom_mode
        unsigned = MavCodec(245, 191)
        wrong = MavCodec(245, 191)
        wrong.setup_signing(WRONG, now_us=NOW_US)
        bad_u, bad_w = attack(unsigned), attack(wrong)
        for f in bad_u + bad_w + exempt(unsigned):
            sitl.send(f)
            time.sleep(0.002)
        after = sitl.collect(1.5)
        types = {m.get_type() for m in after}
        assert "COMMAND_ACK" not in types and "PARAM_VALUE" not in types
        hb_after = [m for m in after if m.get_type() == "HEARTBEAT"]
        assert hb_after and all(not m.base_mode & 128 and m.custom_mode == mode0 for m in hb_after)
        # control: the same kind of request, signed with the key, is obeyed
        good = MavCodec(245, 191)
        good.setup_signing(KEY, now_us=int(time.time() * 1e6))
        sitl.send(good.encode(good.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1)))
        sitl.send(good.encode(good.mav.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)))
        ctl = sitl.collect(1.5)
        pv = [m for m in ctl if m.get_type() == "PARAM_VALUE"]
        assert pv and pv[0].param_id == "COM_OF_LOSS_T" and pv[0].param_value == pytest.approx(1.0)
        acks = [m for m in ctl if m.get_type() == "COMMAND_ACK" and m.command == 176]
        assert acks and acks[-1].result == 0
    finally:
        sm = sitl.stop()
    link = sm["links"]["offboard"]
    assert link["unsigned_rejected"] == len(bad_u)            # PARAM_SET and all, counted
    assert link["bad_signature"] == len(bad_w)
    assert link["frames_ok"] == 3 + 2                          # the exempt three + the control two
    ap = sm["autopilot"]
    assert ap["arm_accepted"] == 0 and ap["setpoints_ok"] == 0 and ap["mode_accepted"] == 1
    assert sm["counters"]["param_sets"] == 0


def test_daemon_core_with_a_key_ignores_unsigned_and_wrong_key_autopilots():
    from offboard.daemon import DaemonCore, Phase
    cfg = load_config(REPO / "configs" / "flight.yaml")
    core = DaemonCore(cfg)
    core.codec.setup_signing(KEY, now_us=NOW_US, require_signing=True)
    core.start(0.0)

    def hb(c):
        return c.encode(c.mav.heartbeat_encode(2, 12, 29, 0x03040000, 3, 3))

    unsigned = MavCodec(1, 1)
    wrong = MavCodec(1, 1)
    wrong.setup_signing(WRONG, now_us=NOW_US)
    right = MavCodec(1, 1)
    right.setup_signing(KEY, now_us=NOW_US)
    for i, c in enumerate((unsigned, wrong) * 3):
        core.on_datagram(hb(c), 0.1 * (i + 1))
    assert core.phase is Phase.WAIT_HEARTBEAT and core.session.heartbeats == 0
    assert core.codec.counters.unsigned_rejected == 3 and core.codec.counters.bad_signature == 3
    core.on_datagram(hb(right), 1.0)
    assert core.session.heartbeats == 1 and core.phase is Phase.WAIT_TELEMETRY


def test_setup_signing_installs_the_key_on_a_running_sitl(tmp_path):
    """`offboard setup-signing` against plant-sitl started without a key: the SITL takes the
    key from SETUP_SIGNING and signs from then on, which the command confirms (exit 0)."""
    ports = tuple(free_udp_ports(4))
    cmd = sitl_command(REPO / "configs" / "flight.yaml", [], ports, tmp_path / "sitl", speed=1.0)
    sitl = DemoSitl(cmd, tmp_path / "sitl.log")
    sitl.start()
    try:
        r = subprocess.run([sys.executable, "-m", "offboard.cli", "setup-signing", "--connect",
                            f"udpin:127.0.0.1:{ports[1]}", "--signing-key", str(keyfile(tmp_path))],
                           capture_output=True, text=True, timeout=60, cwd=REPO)
    finally:
        sitl.stop()
    assert r.returncode == 0, r.stdout + r.stderr
    assert "signs with the key" in r.stdout
    sm = json.loads((tmp_path / "sitl" / "sitl_metrics.json").read_text())
    assert sm["counters"]["signing_installed"] >= 1, sm["counters"]
