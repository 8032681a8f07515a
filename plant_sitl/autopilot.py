"""The autopilot shell (sans-I/O, time is an argument): PX4 main's commander behaviour as the
facts sheet (``shared/px4/INTERFACE.md`` section 13 first) describes it.

* Arming: refused for ``arming_refused_after_boot_s`` after boot (PX4's estimator settling),
  in OFFBOARD without a fresh setpoint stream, in modes that need RC (none in SITL), in
  MISSION (no mission), RTL and LAND. Disarming: refused in the air unless forced.
* Mode changes: while disarmed, any implemented mode is accepted. While armed, OFFBOARD needs
  a valid setpoint younger than COM_OF_LOSS_T; manual modes are refused (no RC).
* Offboard loss: armed in OFFBOARD with no valid setpoint for COM_OF_LOSS_T (+ the delay PX4
  main shows, ``offboard_loss_delay_s``) -> the failsafe action (default RTL), system_status
  CRITICAL. A mode the user selects (DO_SET_MODE, SET_MODE) ends it; NAV_LAND / NAV_RTL
  take over from it without changing the selected mode, which comes back at disarm (genuine
  PX4 main: LAND during the failsafe, ACTIVE, then OFFBOARD again after the auto-disarm).
* Land detector: ground contact for LNDMC_TRIG_TIME = landed (restarted by arming, so PX4's
  "in air for about a second after arming" shows). Auto-disarm COM_DISARM_LAND after landing,
  COM_DISARM_PRFLT after arming without take-off.
* TAKEOFF, LAND, RTL and Hold are flown by the vehicle's position controller on a reference
  that moves at PX4's speeds (MPC_TKO_SPEED, MPC_Z_V_AUTO_DN then MPC_LAND_SPEED below
  MPC_LAND_ALT2, MPC_XY_CRUISE); after TAKEOFF the vehicle holds (AUTO.LOITER).

Units and frames: the autopilot thinks in the plant's frame (ENU, metres, seconds); the
server converts the wire before calling it. How each mode is flown is in ``flight_modes.py``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from . import flight_modes
from . import mission as mp
from . import navigator as nv
from . import wire
from .geo import GeoOrigin, LocalGeo
from .setpoint_rx import Setpoint, SetpointKind
from .vehicle import VehicleSim
from .wire import SEV_CRITICAL, SEV_INFO

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_LANDED_STATE
LANDED_UNDEFINED, ON_GROUND, IN_AIR, TAKING_OFF, LANDING = 0, 1, 2, 3, 4
# MAV_STATE
UNINIT, STANDBY, ACTIVE, CRITICAL = 0, 3, 4, 5

# sitl.offboard_loss_action, GF_ACTION, NAV_RCL_ACT -> the failsafe's mode ("warning" = an
# event only; "terminate" disarms)
_FAILSAFE_MODE = {"rtl": wire.RTL, "land": wire.LAND, "hold": wire.HOLD, "disarm": "terminate"}
_GF_ACTION = {1: "warning", 2: wire.HOLD, 3: wire.RTL, 4: "terminate", 5: wire.LAND}
_RCL_ACTION = {1: wire.HOLD, 2: wire.RTL, 3: wire.LAND, 5: "terminate", 6: "terminate"}
FLOWN_MANUAL_MODES = frozenset({wire.POSCTL, wire.ALTCTL})


class Event(NamedTuple):
    t_s: float
    severity: int
    text: str


class Autopilot:
    def __init__(self, cfg, vehicle: VehicleSim, params: dict):
        self.cfg = cfg
        self.sc = cfg.sitl
        self.v = vehicle
        self.p = params                      # live PX4 parameters (name -> value)
        self.armed = False
        self.user_mode = wire.HOLD if self.sc.mode_after_boot == "hold" else wire.OFFBOARD
        self.failsafe: tuple[int, int] | None = None
        self.cmd_mode: tuple[int, int] | None = None   # NAV_LAND / NAV_RTL, until disarm
        self.last_sp_t = -math.inf           # sim time of the last valid setpoint
        self.last_sp_stamp_ms = -1           # its time_boot_ms
        self.sp: Setpoint | None = None
        self.arm_t = -math.inf
        self.taken_off = False
        self.contact_since = 0.0
        self.airborne_since: float | None = None
        self.landed = True
        self.landed_since = 0.0
        self.events: list[Event] = []
        self.counters = {"arm_accepted": 0, "arm_refused": 0, "disarms": 0, "auto_disarms": 0,
                         "mode_accepted": 0, "mode_refused": 0, "failsafes": 0,
                         "setpoints_ok": 0, "refused_setpoints": 0}
        # auto-mode state
        self._ref_pos = None                 # moving reference position (ENU)
        self._ref_yaw = vehicle.x[8]
        self._hold_ground = True             # Hold entered on the ground: stay idle
        self._brake = None                   # Hold entered while moving: braking velocity
        self._rtl_phase = None
        self._rate_att = None                # rates mode: integrated attitude reference
        self._takeoff_alt = params["MIS_TAKEOFF_ALT"]
        self._rtl_alt = 0.0
        # missions, go-to, orbit, manual control (plant_sitl/mission.py, navigator.py)
        h = cfg.sitl.home
        self.proj = LocalGeo(GeoOrigin(h.lat_deg, h.lon_deg, h.alt_m))   # the local origin
        self.home_enu = (0.0, 0.0, 0.0)
        self.mp = mp.MissionProtocol(self.sc.sysid, self.sc.compid)
        self.nav = nv.MissionRunner()
        self._mission_ver = -1
        self._fence_ver = -1
        self._fence = []
        self._fence_breach = False
        self._cruise: float | None = None       # DO_CHANGE_SPEED
        self._hold_target = None                # DO_REPOSITION: (pos ENU, yaw or None, speed)
        self._orbit = None                      # DO_ORBIT: [centre ENU, radius, speed, angle]
        self._manual: tuple[float, nv.Sticks] | None = None   # last MANUAL_CONTROL (t, sticks)
        self._man_vel = (0.0, 0.0, 0.0)         # POSCTL velocity setpoint (ENU)
        self._enter(self.user_mode, 0.0)

    def home_global(self) -> tuple[float, float, float]:
        return self.proj.global_from_enu(self.home_enu)

    def cruise_speed(self) -> float:
        return self._cruise if self._cruise is not None else self.p["MPC_XY_CRUISE"]

    def manual_fresh(self, t: float) -> bool:
        return self._manual is not None and t - self._manual[0] <= self.p["COM_RC_LOSS_T"]

    # ------------------------------------------------------------------ state for the wire
    @property
    def nav_state(self) -> tuple[int, int]:
        if self.failsafe is not None:
            return self.failsafe
        return self.cmd_mode if self.cmd_mode is not None else self.user_mode

    def signal_fresh(self, t: float) -> bool:
        return t - self.last_sp_t <= self.p["COM_OF_LOSS_T"]

    def arming_check(self, t: float) -> str | None:
        """Why arming would be refused now (None = it would be accepted)."""
        if t < self.sc.arming_refused_after_boot_s:
            return "Arming denied: heading estimate not stable"
        mode = self.nav_state
        if mode == wire.OFFBOARD and not self.signal_fresh(t):
            return "Arming denied: no offboard signal"
        if mode in wire.MANUAL_MODES and not (mode in FLOWN_MANUAL_MODES and self.manual_fresh(t)):
            return "Arming denied: manual control lost"
        if mode == wire.MISSION and not self.mp.valid():
            return "Arming denied: no valid mission"
        if mode == wire.ORBIT:
            return "Arming denied: Orbit not armable"
        if mode in (wire.RTL, wire.LAND):
            return f"Arming denied: {wire.mode_name(mode)} not armable"
        return None

    def system_status(self, t: float) -> int:
        if self.armed:
            return CRITICAL if self.failsafe is not None else ACTIVE
        return STANDBY if self.arming_check(t) is None else UNINIT

    def landed_state(self) -> int:
        if not self.armed:
            return ON_GROUND if self.v.on_ground else IN_AIR
        if self.landed:
            return ON_GROUND
        mode = self.nav_state
        if mode == wire.TAKEOFF:
            return TAKING_OFF
        if mode == wire.LAND or (mode == wire.RTL and self._rtl_phase == "land"):
            return LANDING
        return IN_AIR

    def _event(self, t: float, sev: int, text: str) -> None:
        self.events.append(Event(t, sev, text))

    def _refused(self, t: float, counter: str, why: str) -> int:
        self.counters[counter] += 1
        self._event(t, SEV_CRITICAL, why)
        return TEMPORARILY_REJECTED

    # ------------------------------------------------------------------ commands
    def arm(self, t: float, force: bool = False) -> int:
        if self.armed:
            return ACCEPTED
        why = self.arming_check(t)          # PX4 main runs the checks on a forced arm too
        if why is not None:
            return self._refused(t, "arm_refused", why)
        self.armed = True
        self.arm_t = t
        self.taken_off = False
        self.landed = False                 # land detector restarts on arming
        self.contact_since = t
        self.counters["arm_accepted"] += 1
        self._event(t, SEV_INFO, "Armed by external command")
        self._enter(self.nav_state, t, self._takeoff_alt)   # keep a NAV_TAKEOFF altitude
        return ACCEPTED

    def disarm(self, t: float, force: bool = False, reason: str = "external command") -> int:
        if not self.armed:
            return ACCEPTED
        if not force and not (self.landed or self.v.on_ground):
            self._event(t, SEV_CRITICAL, "Disarming denied: not landed")
            return TEMPORARILY_REJECTED
        self._disarm(t, reason)
        return ACCEPTED

    def _disarm(self, t: float, reason: str) -> None:
        self.armed = False
        self.failsafe = None
        self.cmd_mode = None
        self.counters["disarms"] += 1
        self.v.motors_off()
        self._event(t, SEV_INFO, f"Disarmed by {reason}")
        self._enter(self.nav_state, t)

    def set_mode(self, t: float, mode: tuple[int, int] | None,
                 takeoff_alt_m: float | None = None) -> int:
        if mode is None:
            return self._refused(t, "mode_refused", "Unsupported mode")
        if self.armed:
            why = None
            if mode == wire.OFFBOARD and not self.signal_fresh(t):
                why = "Switching to Offboard is currently not available: no offboard signal"
            elif mode in wire.MANUAL_MODES and not (mode in FLOWN_MANUAL_MODES and self.manual_fresh(t)):
                why = f"Switching to {wire.mode_name(mode)} is currently not available: no RC"
            elif mode == wire.MISSION and not self.mp.valid():
                why = "Switching to Mission is currently not available: no valid mission"
            if why is not None:
                return self._refused(t, "mode_refused", why)
        self.user_mode = mode
        self.failsafe = None            # a mode the user selects takes over from a failsafe
        self.cmd_mode = None
        self.counters["mode_accepted"] += 1
        self._enter(self.nav_state, t, takeoff_alt_m)
        return ACCEPTED

    def command_mode(self, t: float, mode: tuple[int, int]) -> int:
        """NAV_LAND / NAV_RETURN_TO_LAUNCH. Armed, they take over (from a failsafe too) without
        changing the mode the user selected, which comes back after disarming (genuine PX4
        main: back to OFFBOARD after landing). Disarmed, they are a plain mode change."""
        if not self.armed:
            return self.set_mode(t, mode)
        self.failsafe = None
        self.cmd_mode = mode
        self.counters["mode_accepted"] += 1
        self._enter(mode, t)
        return ACCEPTED

    def takeoff(self, t: float, alt_m: float | None = None) -> int:
        given = alt_m is not None and math.isfinite(alt_m) and alt_m > 0.0
        return self.set_mode(t, wire.TAKEOFF, alt_m if given else None)

    # ------------------------------------------------------------------ setpoints
    def setpoint(self, t: float, sp: Setpoint, stamp_ms: int) -> None:
        """A valid setpoint (the server validated it): proof of life, and the target in
        OFFBOARD."""
        self.sp = sp
        self.last_sp_t = t
        self.last_sp_stamp_ms = max(self.last_sp_stamp_ms, int(stamp_ms))
        self.counters["setpoints_ok"] += 1
        if sp.kind != SetpointKind.RATES:
            self._rate_att = None

    # ------------------------------------------------------------------ mode entry
    def _enter(self, mode, t: float, takeoff_alt_m: float | None = None) -> None:
        """The vehicle's reference and the mode's state at entry (``takeoff_alt_m``: TAKEOFF's
        height, default MIS_TAKEOFF_ALT)."""
        x = self.v.x
        self._ref_pos = (x[0], x[1], x[2])
        self._ref_yaw = x[8]
        self._hold_ground = self.v.on_ground
        self._hold_target = None
        # Hold entered while moving: brake horizontally at MPC_ACC_HOR and hold where it
        # stops (PX4's auto flight task), not back at the point of entry
        self._brake = (x[3], x[4], 0.0) if mode == wire.HOLD and not self.v.on_ground else None
        if mode != wire.ORBIT:
            self._orbit = None
        if mode == wire.MISSION and self.nav.finished and self.landed:
            self.nav.reset(0)                   # a finished mission starts again from the top
        if mode == wire.TAKEOFF:
            self._takeoff_alt = (takeoff_alt_m if takeoff_alt_m is not None
                                 else self.p["MIS_TAKEOFF_ALT"])
        if mode == wire.RTL:
            self._rtl_phase = "climb"
            d = math.hypot(x[0] - self.home_enu[0], x[1] - self.home_enu[1])
            cone = d * math.tan(math.radians(self.p["RTL_CONE_ANG"]))
            self._rtl_alt = max(x[2], min(self.p["RTL_RETURN_ALT"], cone))
        else:
            self._rtl_phase = None

    # ------------------------------------------------------------------ periodic update
    def tick(self, t: float, dt: float) -> None:
        """Commander + navigator at the autopilot rate: land detector, auto-disarm,
        failsafe, and the vehicle's command for the current mode."""
        v = self.v
        p = self.p
        # land detector
        if v.on_ground:
            self.airborne_since = None
            if not self.landed and t - self.contact_since >= p["LNDMC_TRIG_TIME"]:
                self.landed = True
                self.landed_since = t
        else:
            self.contact_since = t
            if self.airborne_since is None:
                self.airborne_since = t
            self.landed = False
            if self.armed and not self.taken_off and t - self.airborne_since >= 0.1:
                self.taken_off = True
        if self.armed:
            # auto-disarm
            if not self.taken_off and p["COM_DISARM_PRFLT"] > 0 \
                    and t - self.arm_t >= p["COM_DISARM_PRFLT"] and v.on_ground:
                self.counters["auto_disarms"] += 1
                self._disarm(t, "auto-disarm: no take-off")
            elif self.taken_off and self.landed and p["COM_DISARM_LAND"] > 0 \
                    and t - self.landed_since >= p["COM_DISARM_LAND"]:
                self.counters["auto_disarms"] += 1
                self._disarm(t, "auto-disarm: landed")
        if self.armed and self.nav_state == wire.OFFBOARD \
                and t - self.last_sp_t > p["COM_OF_LOSS_T"] + self.sc.offboard_loss_delay_s:
            self._failsafe_action(t, _FAILSAFE_MODE[self.sc.offboard_loss_action],
                                  "Failsafe activated: no offboard signal")
        if self.armed:
            self._check_fence_and_rc(t)
        if not self.armed:
            v.motors_off()
            return
        # the mode's flight task; Hold (and anything else) holds position
        flight_modes.FLY.get(self.nav_state, flight_modes.fly_hold)(self, t, dt)

    # ------------------------------------------------------------------ navigator commands
    def reposition(self, t: float, target_enu, yaw_enu_rad: float | None, speed: float | None) -> int:
        """DO_REPOSITION with "change mode" (PX4 navigator): Hold, and in the air fly to the
        target at ``speed`` (or the cruise speed) and hold there; on the ground or disarmed
        only the mode changes (PX4 takes a reposition only while armed)."""
        result = self.set_mode(t, wire.HOLD)
        if result == ACCEPTED and self.armed and not self.landed:
            sp = speed if speed is not None and speed > 0.0 else self.cruise_speed()
            self._hold_target = (tuple(target_enu), yaw_enu_rad, sp)
            self._hold_ground = False
        return result

    def change_speed(self, t: float, speed: float) -> int:
        """DO_CHANGE_SPEED: the cruise speed of missions, go-to and RTL (-1 or 0: default)."""
        self._cruise = speed if speed > 0.0 else None
        if self._hold_target is not None:
            target, yaw, _ = self._hold_target
            self._hold_target = (target, yaw, self.cruise_speed())
        return ACCEPTED

    def set_home(self, home_enu) -> int:
        self.home_enu = tuple(home_enu)
        return ACCEPTED

    def orbit(self, t: float, centre_enu, radius_m: float, speed_m_s: float) -> int:
        """DO_ORBIT (multicopter): POSCTL.ORBIT about ``centre_enu``; positive speed is
        clockwise seen from above. Accepted in the air only."""
        if not self.armed or self.landed:
            self._event(t, SEV_CRITICAL, "Orbit command rejected: not in air")
            return TEMPORARILY_REJECTED
        x = self.v.x
        ang = math.atan2(x[1] - centre_enu[1], x[0] - centre_enu[0])
        result = self.set_mode(t, wire.ORBIT)
        if result == ACCEPTED:
            self._orbit = [tuple(centre_enu), radius_m, speed_m_s, ang]
        return result

    def mission_start(self, t: float, first: float) -> int:
        """MAV_CMD_MISSION_START (PX4 commander): AUTO.MISSION and arm; DENIED without a valid
        mission or with a first item outside it."""
        if not self.mp.valid():
            self._event(t, SEV_CRITICAL, "Mission start denied! No valid mission")
            return DENIED
        if math.isfinite(first) and not (-1 <= first < len(self.mp.mission)):
            return DENIED
        if self.set_mode(t, wire.MISSION) != ACCEPTED:
            return TEMPORARILY_REJECTED
        if not self.armed and self.arm(t) != ACCEPTED:
            return TEMPORARILY_REJECTED
        return ACCEPTED

    def pause_continue(self, t: float, cont: float) -> int:
        """DO_PAUSE_CONTINUE: 0 pauses (Hold where it is), 1 continues the mission."""
        if cont == 0.0:
            return self.set_mode(t, wire.HOLD)
        if cont == 1.0:
            return self.set_mode(t, wire.MISSION) if self.mp.valid() else DENIED
        return DENIED

    def manual_control(self, t: float, sticks: nv.Sticks) -> None:
        self._manual = (t, sticks)

    # ------------------------------------------------------------------ geofence, RC loss
    def _failsafe_action(self, t: float, action, text: str) -> None:
        self.counters["failsafes"] += 1
        self._event(t, SEV_CRITICAL, text)
        if action == "warning":
            return
        if action == "terminate":
            self._disarm(t, "failsafe")
            return
        self.failsafe = action
        self._enter(action, t)

    def _check_fence_and_rc(self, t: float) -> None:
        if self._fence_ver != self.mp.changed[mp.FENCE]:
            self._fence_ver = self.mp.changed[mp.FENCE]
            self._fence = nv.fence_shapes(self.mp.fence, self.proj)
            self._fence_breach = False
        if self._fence:
            x = self.v.x
            out = nv.fence_breached(self._fence, x[1], x[0])
            act = int(self.p["GF_ACTION"])
            if out and not self._fence_breach and act != 0:
                self._failsafe_action(t, _GF_ACTION.get(act, wire.HOLD), "Geofence breached")
            self._fence_breach = out
        mode = self.nav_state
        if mode in FLOWN_MANUAL_MODES and self.failsafe is None and not self.manual_fresh(t):
            act = _RCL_ACTION.get(int(self.p["NAV_RCL_ACT"]), wire.RTL)
            self._failsafe_action(t, act, "Failsafe activated: manual control lost")

