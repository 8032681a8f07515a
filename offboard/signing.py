"""Installing the daemon's MAVLink 2 signing key on a vehicle with SETUP_SIGNING, sans-I/O.

    inst = SigningInstaller(key, now_us=clock.wall_us())
    send(inst.start(now)); send(inst.on_datagram(data, now)); send(inst.on_timer(now))
    inst.done, inst.exit_code, inst.reason

1. wait for the autopilot's heartbeat (component 1; the first autopilot heard, or
   ``target_system``);
2. **refuse while it is armed** (the heartbeat's SAFETY_ARMED bit): a key change in flight
   would cut the link the vehicle is flown on (PX4 refuses SETUP_SIGNING while armed too);
3. send SETUP_SIGNING (target, key, initial timestamp) ``repeats`` times (the message has no
   ACK) and sign our own frames from then on;
4. confirm: a heartbeat from the vehicle whose signature verifies with the key within
   ``verify_timeout_s``; a vehicle that keeps sending unsigned frames (signing disabled by
   its configuration) or that arms meanwhile is reported.

SETUP_SIGNING carries the key in clear: send it only over a link you trust (USB, a cable),
never over the radio you want to protect.
"""

from __future__ import annotations

from typing import Optional

from . import px4_modes
from .link.session import MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE, MAV_TYPE_ONBOARD_CONTROLLER
from .transport.codec import SIGNING_EPOCH_US, MavCodec


class InstallExit:
    OK = 0
    FAILED = 1          # no heartbeat, or the vehicle did not start signing
    ARMED = 3           # refused: the vehicle is armed


class SigningInstaller:
    def __init__(self, key: bytes, *, now_us: int, codec: Optional[MavCodec] = None,
                 source_system: int = 1, source_component: int = 191, target_system: int = 0,
                 heartbeat_timeout_s: float = 10.0, verify_timeout_s: float = 3.0,
                 repeats: int = 3, repeat_interval_s: float = 0.2):
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.key = bytes(key)
        self.now_us0 = int(now_us)
        self.codec = codec or MavCodec(source_system, source_component)
        self.target_system = target_system
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.verify_timeout_s = verify_timeout_s
        self.repeats = repeats
        self.repeat_interval_s = repeat_interval_s
        self.state = "wait_heartbeat"
        self.done = False
        self.exit_code: Optional[int] = None
        self.reason = ""
        self.sent_setup = 0
        self.unsigned_heartbeats_after = 0
        self._t0 = 0.0
        self._deadline: Optional[float] = None
        self._next_send: Optional[float] = None
        self._next_hb: Optional[float] = None
        self._out: list[bytes] = []
        self.setpoints_sent = 0           # (the adapter's loop statistics: none here)
        self.trace: list = []

    # ----------------------------------------------------------------- API
    def start(self, now: float) -> list[bytes]:
        self._t0 = now
        self._deadline = now + self.heartbeat_timeout_s
        self._heartbeat(now)
        return self._flush()

    def on_datagram(self, data: bytes, now: float) -> list[bytes]:
        if not self.done:
            for m in self.codec.decode(data):
                if m.get_msgId() == 0 and m.get_srcComponent() == 1:
                    self._on_heartbeat(m, now)
                    if self.done:
                        break
        return self.on_timer(now)

    def on_timer(self, now: float) -> list[bytes]:
        if self.done:
            return self._flush()
        if self._next_hb is not None and now >= self._next_hb:
            self._heartbeat(now)
        if self._next_send is not None and now >= self._next_send:
            self._send_setup(now)
        if self._deadline is not None and now >= self._deadline:
            if self.state == "wait_heartbeat":
                self._finish(InstallExit.FAILED, f"no autopilot heartbeat within {self.heartbeat_timeout_s:g} s")
            else:
                why = ("it keeps sending unsigned frames: signing disabled in its configuration?"
                       if self.unsigned_heartbeats_after else "no heartbeat from it since")
                self._finish(InstallExit.FAILED, f"SETUP_SIGNING sent {self.sent_setup}x but no "
                             f"heartbeat signed with the key within {self.verify_timeout_s:g} s ({why})")
        return self._flush()

    def request_stop(self, now: float, why: str = "signal") -> list[bytes]:
        if not self.done:
            self._finish(InstallExit.FAILED, f"{why}: stopped after {self.sent_setup} SETUP_SIGNING")
        return self._flush()

    def next_deadline(self) -> Optional[float]:
        if self.done:
            return None
        ds = [t for t in (self._deadline, self._next_send, self._next_hb) if t is not None]
        return min(ds) if ds else None

    # ----------------------------------------------------------------- internals
    def _flush(self) -> list[bytes]:
        out, self._out = self._out, []
        return out

    def _heartbeat(self, now: float) -> None:
        self._out.append(self.codec.encode(self.codec.mav.heartbeat_encode(
            MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)))
        self._next_hb = now + 1.0

    def _finish(self, code: int, reason: str) -> None:
        self.done = True
        self.exit_code = code
        self.reason = reason
        self._deadline = self._next_send = self._next_hb = None

    def _on_heartbeat(self, m, now: float) -> None:
        if m.type == MAV_TYPE_ONBOARD_CONTROLLER or m.autopilot == MAV_AUTOPILOT_INVALID:
            return
        sysid = m.get_srcSystem()
        if self.target_system == 0:
            self.target_system = sysid
        if sysid != self.target_system:
            return
        armed = px4_modes.heartbeat_armed(m.base_mode)
        if self.state == "wait_heartbeat":
            if armed:
                self._finish(InstallExit.ARMED, f"vehicle {sysid} is armed: SETUP_SIGNING refused "
                             "(install the key on the ground, disarmed)")
                return
            self.state = "sending"
            self._send_setup(now)
            return
        if armed and self.sent_setup < self.repeats:
            self._next_send = None
            self._finish(InstallExit.ARMED, f"vehicle {sysid} armed during the installation: stopped "
                         f"after {self.sent_setup} SETUP_SIGNING")
            return
        if getattr(m, "_signed", False):
            self._finish(InstallExit.OK, f"vehicle {sysid} signs with the key "
                         f"(SETUP_SIGNING sent {self.sent_setup}x)")
        else:
            self.unsigned_heartbeats_after += 1

    def _send_setup(self, now: float) -> None:
        now_us = self.now_us0 + int(round((now - self._t0) * 1e6))
        ts = max(0, (now_us - SIGNING_EPOCH_US) // 10)
        self._out.append(self.codec.encode(self.codec.mav.setup_signing_encode(
            self.target_system, 1, self.key, ts)))
        self.sent_setup += 1
        if self.sent_setup == 1:
            # from now on our frames are signed; unsigned ones are still read (to see whether
            # the vehicle has started signing)
            self.codec.setup_signing(self.key, now_us=now_us, require_signing=False)
            self._deadline = now + self.verify_timeout_s
        self._next_send = now + self.repeat_interval_s if self.sent_setup < self.repeats else None
