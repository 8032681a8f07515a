"""The SITL's parameters: PX4's full set, as genuine PX4 serves it over MAVLink.

``data/px4_params_sihsim_quadx.csv`` is PX4's parameter set (887 parameters and the
``_HASH_CHECK`` row) read back over MAVLink from genuine PX4 main of 2026-03-02 (commit
02e73e3b6f48, ``px4_sitl_default``, airframe 10040 sihsim_quadx, every parameter at its
default); see ``data/PROVENANCE.md``. Each parameter the SITL serves is one of:

* **wired**: the SITL's behaviour reads it (``sitl.px4`` of the config: COM_OF_LOSS_T,
  COM_DISARM_LAND, MPC_* speeds, MIS_TAKEOFF_ALT, RTL_*, LNDMC_TRIG_TIME ...; the navigator's
  ``NAVIGATION_WIRED`` at the CSV's value: NAV_ACC_RAD, NAV_MC_ALT_RAD, GF_ACTION, NAV_RCL_ACT,
  COM_RC_LOSS_T, MPC_VEL_MANUAL, MPC_XY_VEL_MAX, MPC_ACC_HOR, MAN_DEADZONE ...; the attitude
  law's gains ``ATC_*``, which PX4 does not have); settable within its bounds, and a new value
  takes effect at once;
* **derived**: it describes the simulated vehicle and is computed from the active config
  (SIH_MASS, SIH_IXX/IYY/IZZ, SIH_L_ROLL/PITCH, SIH_T_MAX, SIH_KDV, SIH_T_TAU, SIH_LOC_*,
  MAV_SYS_ID, MAV_COMP_ID); setting it is stored and echoed, and changes nothing (as on PX4,
  where SIH reads its parameters at start);
* **served**: everything else, at the CSV's default; PARAM_SET stores and echoes it, and
  nothing reads it (PX4's own inner loop gains MC_* among them: the SITL's inner loop is the
  paper's attitude ANN-TSMC, whose gains are the ``ATC_*``).

Wire encoding as PX4: INT32 (6) byte-wise in the float field, REAL32 (9). Index order: by
name, as PX4 orders its used parameters. PARAM_REQUEST_LIST is answered as PX4's
``MavlinkParametersManager`` does (``mavlink_parameters.cpp``): ``_HASH_CHECK`` first (type
UINT32, index -1), then the parameters by index, at most ``BURST`` per iteration of its
MAVLink loop over UDP, every ``BURST_PERIOD_US`` (``MAVLINK_MIN_INTERVAL``, the period of
the loop on a 4 MB/s SITL link): 888 messages in about 67 ms, never a burst of 888 datagrams.
A request while a list is being sent restarts it at index 0 without the hash; PARAM_SET of
``_HASH_CHECK`` stops it (MAV_HASH_CHK_EN 1). An unknown name in PARAM_SET or
PARAM_REQUEST_READ gets no answer (PX4 logs "unknown param" on its console).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import struct
import zlib
from pathlib import Path

from pymavlink.dialects.v20 import common as M

from . import wire

INT32, REAL32, UINT32 = 6, 9, 5
HASH_NAME = "_HASH_CHECK"
BURST = 20                       # mavlink_parameters.cpp send(): 20 at once over UDP
BURST_PERIOD_US = 1500           # mavlink_main.h MAVLINK_MIN_INTERVAL
PARAM_LIST = -22                 # the link's stream-table key of a list being sent (not a msg id)
PX4_CSV = Path(__file__).with_name("data") / "px4_params_sihsim_quadx.csv"
# names the SITL identifies itself with: PARAM_SET refused (they would need a restart)
READONLY = frozenset({"MAV_SYS_ID", "MAV_COMP_ID", "MAV_TYPE"})
# PX4 parameters the navigator and the autopilot read from this table at the CSV's value
# (plant_sitl/navigator.py, autopilot.py: missions, geofence, go-to, manual control, RC loss):
# wired, settable within these bounds (ge, gt, le, lt), in effect at once
NAVIGATION_WIRED = {
    "NAV_ACC_RAD": (None, 0.0, 200.0, None), "NAV_MC_ALT_RAD": (None, 0.0, 200.0, None),
    "GF_ACTION": (0, None, 5, None), "NAV_RCL_ACT": (0, None, 6, None),
    "COM_RC_LOSS_T": (None, 0.0, 35.0, None), "MPC_VEL_MANUAL": (None, 0.0, 20.0, None),
    "MPC_XY_VEL_MAX": (None, 0.0, 20.0, None), "MPC_Z_VEL_MAX_UP": (None, 0.0, 8.0, None),
    "MPC_Z_VEL_MAX_DN": (None, 0.0, 4.0, None), "MPC_MAN_Y_MAX": (0.0, None, 400.0, None),
    "MPC_MAN_TILT_MAX": (0.0, None, 90.0, None), "MAN_DEADZONE": (0.0, None, 1.0, None),
    "MPC_Z_VEL_P_ACC": (None, 0.0, 15.0, None), "MPC_YAWRAUTO_MAX": (None, 0.0, 360.0, None),
    "MPC_ACC_HOR": (None, 0.0, 15.0, None),
}


def load_px4_defaults(path: Path = PX4_CSV) -> dict[str, tuple[int, float | int]]:
    """name -> (mav_param_type, value) of the CSV (without ``_HASH_CHECK``)."""
    out: dict[str, tuple[int, float | int]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            name, ptype = row["name"], int(row["mav_param_type"])
            if name == HASH_NAME:
                continue
            if ptype == INT32:
                out[name] = (INT32, int(row["value"]))
            elif ptype == REAL32:
                out[name] = (REAL32, _f32(float(row["value"])))
            else:
                raise ValueError(f"{path}: {name}: parameter type {ptype} is not INT32 or REAL32")
    return out


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def derived_values(cfg, sysid: int, compid: int) -> dict[str, float | int]:
    """PX4's names for what the active config says about the simulated vehicle."""
    p = cfg.plant
    ixx, iyy, izz = p.true_inertia_kg_m2
    h = cfg.sitl.home
    t_max = p.rotor_thrust_max_n if p.rotor_thrust_max_n is not None \
        else wire.full_scale_thrust_n(p) / 4.0          # what thrust 1.0 gives per rotor
    return {"SIH_MASS": p.true_mass_kg, "SIH_IXX": ixx, "SIH_IYY": iyy, "SIH_IZZ": izz,
            "SIH_IXY": 0.0, "SIH_IXZ": 0.0, "SIH_IYZ": 0.0,
            "SIH_L_ROLL": p.arm_length_m, "SIH_L_PITCH": p.arm_length_m,
            "SIH_T_MAX": t_max, "SIH_KDV": p.drag_lin_n_s_m[0] * p.drag_scale,
            "SIH_T_TAU": 0.0,                            # no motor lag in the plant
            "SIH_LOC_LAT0": h.lat_deg, "SIH_LOC_LON0": h.lon_deg, "SIH_LOC_H0": h.alt_m,
            "MAV_SYS_ID": sysid, "MAV_COMP_ID": compid, "MAV_TYPE": 2}


class ParamTable:
    """The parameters, their types, bounds (wired ones) and kinds; values live in
    ``values`` (name -> int | float), which the autopilot reads."""

    def __init__(self, server, px4_defaults: dict | None = None):
        cfg = server.cfg
        self.server = server
        defaults = load_px4_defaults() if px4_defaults is None else px4_defaults
        self.values: dict = {}
        self.types: dict = {}
        self.bounds: dict = {}
        self.kind: dict = {}                            # wired | derived | served
        self.readonly: set = set(READONLY)
        for name, (ptype, v) in defaults.items():
            self._add(name, v, ptype, (None,) * 4, "served")
        for name, bounds in NAVIGATION_WIRED.items():
            if name not in defaults:
                raise ValueError(f"PX4's parameter set has no {name} (the navigator reads it)")
            self.bounds[name], self.kind[name] = bounds, "wired"
        for name, v in derived_values(cfg, server.sysid, server.compid).items():
            ptype = defaults.get(name, (REAL32 if isinstance(v, float) else INT32,))[0]
            self._add(name, v, ptype, (None,) * 4, "derived")
        for f in dataclasses.fields(cfg.sitl.px4):
            v = getattr(cfg.sitl.px4, f.name)
            ptype = defaults.get(f.name, (INT32 if isinstance(v, int) else REAL32,))[0]
            self._add(f.name, v, ptype, (f.metadata.get("ge"), f.metadata.get("gt"),
                                         f.metadata.get("le"), f.metadata.get("lt")), "wired")
        ac = cfg.attitude_controller
        for key in ("alpha", "beta", "c1", "c2"):
            for i, ax in enumerate("RPY"):
                self._add(f"ATC_{key.upper()}_{ax}", float(getattr(ac, key)[i]), REAL32,
                          (None, 0.0, 1.0 if key == "beta" else 1e5, None) if key != "c2"
                          else (0.0, None, 1e5, None), "wired")
        self._add("ATC_EPS", float(ac.eps), REAL32, (None, 0.0, 100.0, None), "wired")
        self._add("ATC_RBF_GAMMA", float(ac.rbf.gamma), REAL32, (0.0, None, 1e6, None), "wired")
        self.px4_inner = ()
        if ac.law == "px4":
            # PX4's inner loop flies the vehicle: its gains are served under PX4's names, wired
            for f in dataclasses.fields(ac.px4):
                m = f.metadata
                ptype = defaults.get(f.name, (REAL32,))[0]
                self._add(f.name, float(getattr(ac.px4, f.name)), ptype,
                          (m.get("ge"), m.get("gt"), m.get("le"), m.get("lt")), "wired")
            self.px4_inner = tuple(f.name for f in dataclasses.fields(ac.px4))
        self.names = sorted(self.values)
        self.index = {n: i for i, n in enumerate(self.names)}

    def _add(self, name, value, ptype, bounds, kind) -> None:
        assert len(name) <= 16, name
        if ptype == INT32:
            value = int(round(value))
        self.values[name] = value
        self.types[name] = ptype
        self.bounds[name] = bounds
        self.kind[name] = kind

    def wire_value(self, name: str) -> float:
        v = self.values[name]
        if self.types[name] == INT32:
            return struct.unpack("<f", struct.pack("<i", int(v)))[0]
        return float(v)

    def from_wire(self, name: str, value: float, ptype: int):
        if self.types[name] == INT32:
            if ptype in (1, 2, 3, 4, 5, 6):        # integer types, byte-wise
                return struct.unpack("<i", struct.pack("<f", value))[0]
            return int(round(value)) if math.isfinite(value) else None
        return float(value)

    def set(self, name: str, value) -> bool:
        """Store a value (wired: within its bounds, applied at once). False: refused, kept."""
        if value is None or name in self.readonly:
            return False
        if isinstance(value, float) and not math.isfinite(value):
            return False
        ge, gt, le, lt = self.bounds[name]
        if (ge is not None and value < ge) or (gt is not None and value <= gt) \
                or (le is not None and value > le) or (lt is not None and value >= lt):
            return False
        self.values[name] = _f32(value) if self.types[name] == REAL32 and self.kind[name] != "wired" \
            else value
        if name.startswith("ATC_") or name in self.px4_inner:
            self.apply_attitude_gains()
        return True

    def apply_attitude_gains(self) -> None:
        """The ATC_* (and PX4 inner-loop) values to the vehicle's attitude law."""
        v = self.values
        ac = self.server.cfg.attitude_controller
        new = dataclasses.replace(
            ac, alpha=tuple(v[f"ATC_ALPHA_{a}"] for a in "RPY"), beta=tuple(v[f"ATC_BETA_{a}"] for a in "RPY"),
            c1=tuple(v[f"ATC_C1_{a}"] for a in "RPY"), c2=tuple(v[f"ATC_C2_{a}"] for a in "RPY"),
            eps=v["ATC_EPS"], rbf=dataclasses.replace(ac.rbf, gamma=v["ATC_RBF_GAMMA"]))
        if self.px4_inner:
            new = dataclasses.replace(new, px4=dataclasses.replace(
                ac.px4, **{k: v[k] for k in self.px4_inner}))
        self.server.vehicle.set_attitude_gains(new)

    def hash_check(self) -> int:
        """CRC-32 over names and wire values (QGC compares it with its cache), as uint32."""
        h = 0
        for n in self.names:
            h = zlib.crc32(n.encode() + struct.pack("<f", self.wire_value(n)), h)
        return h & 0xFFFFFFFF

    def hash_wire_value(self) -> float:
        return struct.unpack("<f", struct.pack("<I", self.hash_check()))[0]


class ListSender:
    """PARAM_REQUEST_LIST on one link: where the list is (-1 = the hash next, None = idle)."""

    def __init__(self):
        self.next_index: int | None = None

    def request(self) -> bool:
        """A PARAM_REQUEST_LIST: start (hash first), or restart at 0 if sending. Returns
        True if the sender was idle (so its schedule must start)."""
        idle = self.next_index is None
        self.next_index = -1 if idle else 0
        return idle

    def stop(self) -> None:
        self.next_index = None

    def burst(self, table: ParamTable):
        """The next up to BURST (name or HASH_NAME) entries; None when the list is done."""
        i = self.next_index
        if i is None:
            return None
        n = len(table.names)
        end = min(i + BURST, n)
        self.next_index = end if end < n else None
        return [HASH_NAME if j < 0 else table.names[j] for j in range(i, end)]


# The parameter protocol of a SITL server ``srv``: PARAM_REQUEST_LIST / _READ / PARAM_SET
# answered with PARAM_VALUE on the link the request came in on; the list paced by the link's
# ListSender in the server's stream schedule (links.py).

def _pid(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


def request_list(srv, link, m) -> None:
    if srv._for_me(m, any_system=False) and link.param_list.request():
        link.set_interval(PARAM_LIST, BURST_PERIOD_US, srv.clock.t_us)
        srv.output.reschedule()


def request_read(srv, link, m) -> None:
    if not srv._for_me(m):
        return
    names = srv.params.names
    if m.param_index >= 0:
        if m.param_index < len(names):
            param_value(srv, link, names[m.param_index], m.param_index)
    else:
        name = _pid(m.param_id)
        if name == HASH_NAME:
            param_value(srv, link, HASH_NAME, -1)
        elif name in srv.params.values:
            param_value(srv, link, name, srv.params.index[name])
        else:
            srv.counters["param_unknown"] += 1


def param_set(srv, link, m) -> None:
    if not srv._for_me(m):
        return
    name = _pid(m.param_id)
    if name == HASH_NAME:                      # "stop sending" (MAV_HASH_CHK_EN 1)
        link.param_list.stop()
    elif name in srv.params.values:
        value = srv.params.from_wire(name, m.param_value, m.param_type)
        if srv.params.set(name, value):
            srv.counters["param_sets"] += 1
        param_value(srv, link, name, srv.params.index[name])
    else:                                      # PX4: console "unknown param", no answer
        srv.counters["param_unknown"] += 1


def param_value(srv, link, name: str, index: int) -> None:
    if name == HASH_NAME:
        value, ptype = srv.params.hash_wire_value(), UINT32
    else:
        value, ptype = srv.params.wire_value(name), srv.params.types[name]
    srv._send(link, (M.MAVLink_param_value_message,
                     (name.encode(), value, ptype, len(srv.params.names), index & 0xFFFF)))


def param_burst(srv, link) -> None:
    """The next burst of a PARAM_REQUEST_LIST on ``link`` (params.py)."""
    names = link.param_list.burst(srv.params)
    for name in names or ():
        param_value(srv, link, name, -1 if name == HASH_NAME else srv.params.index[name])
    if link.param_list.next_index is None:
        link.param_done = True
