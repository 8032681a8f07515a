"""A scripted, sans-I/O fake PX4 for the daemon's unit tests (not the SITL).

Point mass under the commanded thrust vector with a perfect attitude loop, PX4's mode and
arming rules in the small: two ACKs per DO_SET_MODE, arming refused for ``arm_refused_s``
after boot (with a STATUSTEXT), arming in OFFBOARD only with a fresh setpoint stream,
NAV_LAND descends and auto-disarms ``disarm_after_s`` after touchdown, offboard loss after
1 s -> AUTO.RTL. Its own quaternion and thrust reading (numpy), independent of offboard.*.
TIMESYNC requests are answered with its time (ns). ``uplink_delay_steps`` holds every datagram
from the daemon that many position periods before the vehicle sees it (a slow link).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

OFFBOARD = (6, 0)
HOLD = (4, 3)
LAND = (4, 6)
RTL = (4, 5)


def cm(main, sub):
    return (main << 16) | (sub << 24)


def rot(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class FakePx4:
    def __init__(self, *, mass_kg=0.74, g=9.81, hover_norm=0.5, arm_refused_s=2.0,
                 refuse_offboard=False, disarm_after_s=2.0, land_speed=1.5, rate_hz=100.0,
                 heading_ned=0.0, autopilot=12, uplink_delay_steps=0):
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.m, self.g = mass_kg, g
        self.full_n = mass_kg * g / hover_norm
        self.arm_refused_s = arm_refused_s
        self.refuse_offboard = refuse_offboard
        self.disarm_after_s = disarm_after_s
        self.land_speed = land_speed
        self.dt = 1.0 / rate_hz
        self.autopilot = autopilot
        self.t = 0.0
        self.k = 0
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)
        h = heading_ned / 2
        self.q = np.array([math.cos(h), 0, 0, math.sin(h)])
        self.mode = HOLD
        self.armed = False
        self.sp = None              # (q, thrust_norm, t_received, time_boot_ms)
        self.touchdown_t = None
        self.silent = False         # no heartbeat
        self.setpoints = []         # (time_boot_ms, q, thrust)
        self.acks = []
        self.commands = []
        self.rx = mavlink2.MAVLink(None)
        self.uplink_delay_steps = uplink_delay_steps
        self.uplink = []            # (step due, datagram)

    # ------------------------------------------------------------------ wire
    def _pack(self, msg) -> bytes:
        b = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(b)

    def tb(self) -> int:
        return int(round(self.t * 1000))

    def heartbeat(self) -> bytes:
        base = 1 | (128 if self.armed else 0)
        return self._pack(self.mav.heartbeat_encode(2, self.autopilot, base, cm(*self.mode),
                                                    4 if self.armed else 3))

    def receive(self, data: bytes) -> list[bytes]:
        if self.uplink_delay_steps:
            self.uplink.append((self.k + self.uplink_delay_steps, data))
            return []
        return self._receive_now(data)

    def _receive_now(self, data: bytes) -> list[bytes]:
        out = []
        for i in range(len(data)):
            try:
                m = self.rx.parse_char(data[i:i + 1])
            except Exception:
                continue
            if m is None:
                continue
            out += self._on(m)
        return out

    def _ack(self, cmd, result):
        self.acks.append((cmd, result))
        return self._pack(self.mav.command_ack_encode(cmd, result, 0, 0, 1, 191))

    def _on(self, m) -> list[bytes]:
        t = m.get_type()
        if t == "TIMESYNC" and m.tc1 == 0:
            return [self._pack(self.mav.timesync_encode(int(round(self.t * 1e9)), m.ts1))]
        if t == "SET_ATTITUDE_TARGET":
            self.sp = (np.array(m.q), m.thrust, self.t, m.time_boot_ms)
            self.setpoints.append((m.time_boot_ms, tuple(m.q), m.thrust, m.type_mask))
            return []
        if t != "COMMAND_LONG":
            return []
        c = m.command
        self.commands.append((self.t, c, m.param1, m.param2, m.param3))
        if c == 511:
            return [self._ack(c, 0)]
        if c == 176:
            want = (int(m.param2), int(m.param3))
            out = [self._ack(c, 0)]          # the receiver's immediate ACCEPTED
            if want == OFFBOARD and (self.refuse_offboard or (self.armed and not self._fresh())):
                return out + [self._ack(c, 1)]
            self.mode = want
            return out + [self._ack(c, 0)]
        if c == 400:
            if m.param1 == 1:
                if self.t < self.arm_refused_s:
                    st = self._pack(self.mav.statustext_encode(4, b"Arming denied: heading estimate not stable"))
                    return [st, self._ack(c, 1)]
                if self.mode == OFFBOARD and not self._fresh():
                    return [self._ack(c, 1)]
                self.armed = True
                self.armed_t = self.t
                return [self._ack(c, 0)]
            self.armed = False
            return [self._ack(c, 0)]
        if c == 21:
            self.mode = LAND
            return [self._ack(c, 0)]
        if c == 20:
            self.mode = RTL
            return [self._ack(c, 0)]
        return [self._ack(c, 3)]

    def _fresh(self):
        return self.sp is not None and self.t - self.sp[2] < 1.0

    # ------------------------------------------------------------------ physics
    def step(self) -> list[bytes]:
        """Advance one position period; returns what the vehicle sends."""
        dt = self.dt
        self.t = round(self.t + dt, 9)
        self.k += 1
        out = []
        while self.uplink and self.uplink[0][0] <= self.k:
            out += self._receive_now(self.uplink.pop(0)[1])
        if self.armed and self.mode == OFFBOARD and self.sp is not None:
            if self.t - self.sp[2] > 1.0:
                self.mode = RTL              # offboard loss failsafe
        if self.armed and self.mode == OFFBOARD and self.sp is not None:
            q, thr = self.sp[0], self.sp[1]
            self.q = q / np.linalg.norm(q)
            f = rot(self.q) @ np.array([0, 0, -thr * self.full_n])
            acc = f / self.m + np.array([0, 0, self.g])
            self.vel = self.vel + acc * dt
            self.pos = self.pos + self.vel * dt
        elif self.armed and self.mode in (LAND, RTL):
            self.vel = np.array([0.0, 0.0, self.land_speed])
            self.pos = self.pos + self.vel * dt
        else:
            self.vel = np.zeros(3)
        if self.pos[2] >= 0.0:              # ground (NED z down)
            self.pos[2] = 0.0
            self.vel[2] = min(self.vel[2], 0.0)
            if self.armed and self.mode in (LAND, RTL):
                if self.touchdown_t is None:
                    self.touchdown_t = self.t
                if self.t - self.touchdown_t >= self.disarm_after_s:
                    self.armed = False
        if self.k % int(round(1.0 / dt)) == 1 and not self.silent:
            out.append(self.heartbeat())
        tb = self.tb()
        out.append(self._pack(self.mav.attitude_quaternion_encode(tb, *self.q, 0, 0, 0)))
        out.append(self._pack(self.mav.local_position_ned_encode(tb, *self.pos, *self.vel)))
        return out


def exchange(core, fake, to_core, now):
    """Deliver vehicle datagrams to the core and its answers back, until both are quiet."""
    to_core = list(to_core)
    while to_core:
        d = to_core.pop(0)
        for b in core.on_datagram(d, now):
            to_core += fake.receive(b)


def run(core, fake, *, max_s=120.0, on_step=None, wall_per_step=None):
    """Drive ``core`` against ``fake`` in simulation time: the daemon's clock = vehicle time
    (+ ``wall_per_step`` seconds per step if given). Returns the daemon time at the end."""
    now = 0.0
    back = []
    for b in core.start(now):
        back += fake.receive(b)
    exchange(core, fake, back, now)
    n = int(max_s / fake.dt)
    for i in range(n):
        now = fake.t + fake.dt if wall_per_step is None else now + wall_per_step
        exchange(core, fake, fake.step(), now)
        for _ in range(100):
            dl = core.next_deadline()
            if dl is None or dl > now or core.done:
                break
            back = []
            for b in core.on_timer(now):
                back += fake.receive(b)
            exchange(core, fake, back, now)
        if on_step is not None:
            on_step(now, core, fake)
        if core.done:
            break
    return now
