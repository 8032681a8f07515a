"""Reading .tlog recordings: what systems talked, how much, and what happened when.

:func:`scan_tlog` walks a .tlog record by record (8-byte big-endian microseconds + one MAVLink
frame) and also reports the bytes that are not part of any record (noise, padding), which
:func:`offboard.transport.tlog.read_tlog` skips silently. :func:`inspect_tlog` decodes every
record with :class:`~offboard.transport.codec.MavCodec` (so a corrupt or unknown frame is
counted, never fatal) and builds the summary that ``offboard inspect`` prints:

* ``systems``: every (sysid, compid) seen, with its HEARTBEAT type/autopilot, frame count
  and ``seq_lost``, the frames missing from its sequence numbers (as pymavlink's mavloss counts
  them, but frames of ids unknown to pymavlink count as received: 0 on a tlog of one link);
* ``messages``: count and mean rate (count / log duration) by message name, per source too;
  frames of message ids the dialect does not know appear as ``UNKNOWN_<id>``;
* ``corrupt_frames`` (bad CRC / length / header / signature), ``unknown_frames`` (unknown
  message id from a system that also sent CRC-checked frames), ``noise_frames`` (unknown-id frames
  from a system id that never sent a CRC-checked frame in the whole log: radio noise with
  valid-looking framing; such ids are not listed as systems), ``noise_bytes``;
* ``link_gaps``: more than :data:`LINK_GAP_S` without an autopilot heartbeat, per autopilot;
* ``reboots``: an autopilot's ``time_boot_ms`` going back within one message stream;
* ``estimator_resets`` and ``altitude``: LOCAL_POSITION_NED jumps that its own velocity does not
  explain (the height is summarised per segment between them and stitched across them), and
  steps of ODOMETRY.reset_counter (the estimator's own count; any reset, attitude included);
* ``timeline``: a list of dicts ``{"t_s", "sysid", "compid", "kind", ...}`` where ``t_s`` is
  seconds from the first record and ``kind`` is one of :data:`TIMELINE_KINDS`.

Heartbeat-derived entries (arm, disarm, mode, system_status) come only from autopilots
(HEARTBEAT.autopilot != MAV_AUTOPILOT_INVALID); a ground station's or companion's heartbeat
carries no vehicle state. ``command`` entries (COMMAND_LONG / COMMAND_INT sent by anyone) are
kept so that an ACK can be read next to the request it answers.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from pymavlink.dialects.v20 import common as mavlink2

from . import px4_modes
from .transport.codec import MavCodec
from .transport.tlog import frame_len

TIMELINE_KINDS = ("arm", "disarm", "mode", "system_status", "landed_state", "ack", "command",
                  "statustext", "event", "invalid_setpoint", "link_gap", "reboot",
                  "estimator_reset")

LINK_GAP_S = 3.0              # no autopilot heartbeat for longer than this: a link gap
# A LOCAL_POSITION_NED step is an estimator reset when, on some axis, it differs from what the
# mean of the two samples' velocities explains over their time_boot_ms interval dt by more than
# RESET_JUMP_M + RESET_ACCEL_M_S2 * dt**2 (the second term allows for the acceleration changing
# between samples; real logs: at most 0.07 m at 30 Hz and 0.28 m at 0.36 Hz).
RESET_JUMP_M = 1.0
RESET_ACCEL_M_S2 = 1.0

MAV_AUTOPILOT_INVALID = 8
MSG_ID_EVENT = 410            # PX4's EVENT; pymavlink 2.4.50's common dialect lacks it
QUAT_NORM_TOL = 1e-3
# PX4 events: log_levels = internal << 4 | external (src/lib/events, LogLevel)
PX4_EVENT_LOG_LEVELS = {0: "EMERGENCY", 1: "ALERT", 2: "CRITICAL", 3: "ERROR", 4: "WARNING",
                        5: "NOTICE", 6: "INFO", 7: "DEBUG", 8: "PROTOCOL", 9: "DISABLED"}

_TS = struct.Struct(">Q")

# SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK)
_ATT_RATE_FIELDS = ((1, "body_roll_rate"), (2, "body_pitch_rate"), (4, "body_yaw_rate"))
_ATT_THROTTLE_IGNORE = 64
_ATT_ATTITUDE_IGNORE = 128

# SET_POSITION_TARGET_* type_mask bits (POSITION_TARGET_TYPEMASK) -> the fields they cover
_POS_TARGET_FIELDS_LOCAL = ((1, "x"), (2, "y"), (4, "z"), (8, "vx"), (16, "vy"), (32, "vz"),
                            (64, "afx"), (128, "afy"), (256, "afz"), (1024, "yaw"),
                            (2048, "yaw_rate"))
_POS_TARGET_FIELDS_GLOBAL = ((8, "vx"), (16, "vy"), (32, "vz"), (64, "afx"), (128, "afy"),
                             (256, "afz"), (1024, "yaw"), (2048, "yaw_rate"), (4, "alt"))
# the setpoint messages judged, and their fields that must be finite unless masked
SETPOINT_FIELDS = {"SET_ATTITUDE_TARGET": _ATT_RATE_FIELDS,
                   "SET_POSITION_TARGET_LOCAL_NED": _POS_TARGET_FIELDS_LOCAL,
                   "SET_POSITION_TARGET_GLOBAL_INT": _POS_TARGET_FIELDS_GLOBAL}


def _enum_name(enum: str, value: int) -> str:
    """The name of an enum value without the enum's prefix (MAV_STATE_ACTIVE -> ACTIVE)."""
    entry = mavlink2.enums.get(enum, {}).get(int(value))
    if entry is None:
        return str(value)
    return entry.name.removeprefix(enum + "_")


@dataclass(frozen=True)
class Record:
    t_us: int
    packet: bytes
    offset: int          # byte offset of the record's timestamp in the file


@dataclass(frozen=True)
class Noise:
    offset: int
    length: int


_MAX_GAP_US = 24 * 3600 * 1_000_000


def _crc_ok(mav, frame: bytes) -> bool:
    """The frame decodes with its CRC checked (a frame of an unknown id cannot be checked)."""
    try:
        m = mav.decode(bytearray(frame))
    except Exception:                 # pymavlink's MAVError: not a frame here
        return False
    return not isinstance(m, mavlink2.MAVLink_unknown)


def scan_tlog(data: bytes) -> Iterator[Record | Noise]:
    """Records and the noise between them, in file order.

    A record is 8 timestamp bytes followed by a frame whose length its header gives (the
    framing of ``read_tlog``). Noise can imitate that, so after the first record a candidate
    is taken only if its timestamp is within a day of the previous record's and either the
    next record (a frame start after a timestamp within a day of this one) or the end of the
    file follows it, or its frame decodes (CRC checked, so not an unknown id). A truncated
    frame therefore does not swallow the record after it: its bytes are noise and the scan
    resynchronises."""
    i = 0
    n = len(data)
    noise_start = None
    t_prev = None
    checker = None
    while i < n:
        ln = frame_len(data, i + 8) if i + 8 < n else None
        ok = ln is not None and i + 8 + ln <= n
        if ok and t_prev is not None:
            t = _TS.unpack_from(data, i)[0]
            j = i + 8 + ln
            ok = abs(t - t_prev) <= _MAX_GAP_US
            if ok and not (j == n or (frame_len(data, j + 8) is not None
                                      and abs(_TS.unpack_from(data, j)[0] - t) <= _MAX_GAP_US)):
                if checker is None:
                    checker = mavlink2.MAVLink(None)
                ok = _crc_ok(checker, data[i + 8:j])
        if not ok:
            if noise_start is None:
                noise_start = i
            i += 1
            continue
        if noise_start is not None:
            yield Noise(noise_start, i - noise_start)
            noise_start = None
        t_prev = _TS.unpack_from(data, i)[0]
        yield Record(t_prev, data[i + 8:i + 8 + ln], i)
        i += 8 + ln
    if noise_start is not None:
        yield Noise(noise_start, n - noise_start)


def frame_header(packet: bytes) -> tuple[int, int, int] | None:
    """(sysid, compid, msgid) read from a frame's header, without checking it."""
    if len(packet) >= 10 and packet[0] == 0xFD:
        return packet[5], packet[6], packet[7] | (packet[8] << 8) | (packet[9] << 16)
    if len(packet) >= 6 and packet[0] == 0xFE:
        return packet[3], packet[4], packet[5]
    return None


def decode_px4_event(packet: bytes) -> dict | None:
    """PX4's EVENT (410) payload: id u32, event_time_boot_ms u32, sequence u16,
    destination_component u8, destination_system u8, log_levels u8, arguments u8[40]
    (MAVLink 2 truncates trailing zero bytes; they are restored here)."""
    if len(packet) < 12 or packet[0] != 0xFD:
        return None
    plen = packet[1]
    payload = bytes(packet[10:10 + plen]).ljust(53, b"\0")
    ev_id, t_ms, seq, dcomp, dsys, levels = struct.unpack_from("<IIHBBB", payload)
    args = payload[15:53].rstrip(b"\0")
    return {"event_id": ev_id, "event_time_boot_ms": t_ms, "sequence": seq,
            "log_level": PX4_EVENT_LOG_LEVELS.get(levels & 0x0F, str(levels & 0x0F)),
            "args_hex": args.hex()}


def _finite(*xs) -> bool:
    return all(math.isfinite(float(x)) for x in xs)


def setpoint_problems(msg) -> list[str]:
    """Why a setpoint message must not be flown (empty when it is valid). Only the fields its
    type_mask says are used are judged."""
    name = msg.get_type()
    out: list[str] = []
    if name not in SETPOINT_FIELDS:
        return out
    tm = int(msg.type_mask)
    if name == "SET_ATTITUDE_TARGET":
        if not tm & _ATT_ATTITUDE_IGNORE:
            q = [float(x) for x in msg.q]
            if not _finite(*q):
                out.append("q not finite")
            else:
                norm = math.sqrt(sum(x * x for x in q))
                if abs(norm - 1.0) > QUAT_NORM_TOL:
                    out.append(f"|q| = {norm:.6g}" + (" (zero quaternion)" if norm == 0.0 else ""))
        if not tm & _ATT_THROTTLE_IGNORE:
            t = float(msg.thrust)
            if not math.isfinite(t):
                out.append("thrust not finite")
            elif not 0.0 <= t <= 1.0:
                out.append(f"thrust {t:.6g} outside 0..1")
    for bit, field in SETPOINT_FIELDS[name]:
        if not tm & bit and not _finite(getattr(msg, field)):
            out.append(f"{field} not finite")
    return out


def _fmt_params(msg) -> list:
    out = []
    for i in range(1, 8):
        v = getattr(msg, f"param{i}", None)
        if v is not None:
            out.append(None if math.isnan(float(v)) else float(v))
    return out


def inspect_tlog(path: str | Path) -> dict:
    """The summary ``offboard inspect --json`` prints (see the module docstring)."""
    data = Path(path).read_bytes()
    codec = MavCodec(255, 190)
    c = codec.counters
    systems: dict[tuple[int, int], dict] = {}
    messages: dict[str, dict] = {}
    timeline: list[dict] = []
    noise_segments = []
    corrupt = 0
    unknown = 0
    records = 0
    t0 = None
    t_last = None
    hb_state: dict[tuple[int, int], dict] = {}
    landed: dict[tuple[int, int], int] = {}
    alt: dict[tuple[int, int], dict] = {}
    verified_sysids: set[int] = set()          # sent at least one CRC-checked frame
    autopilots: set[tuple[int, int]] = set()   # sent an autopilot heartbeat
    hb_times: dict[tuple[int, int], list] = {}
    boot: dict[tuple[int, int], dict] = {}     # time_boot_ms streams of each source
    reboots: list[dict] = []
    resets: list[dict] = []
    odo_resets: dict[tuple[int, int], int] = {}

    def sysentry(key):
        return systems.setdefault(key, {"sysid": key[0], "compid": key[1], "frames": 0,
                                        "heartbeats": 0, "type": None, "autopilot": None,
                                        "seq_lost": 0})

    last_seq: dict[tuple[int, int], int] = {}

    def sequence(key, packet):
        # frames missing from the sender's sequence (per system/component, as pymavlink's
        # mavloss counts them; frames of ids unknown to the dialect count as received)
        seq = packet[4] if packet[0] == 0xFD else packet[2]
        prev = last_seq.get(key)
        if prev is not None:
            systems[key]["seq_lost"] += (seq - prev - 1) % 256
        last_seq[key] = seq

    def count(name, key):
        m = messages.setdefault(name, {"count": 0, "by_source": {}})
        m["count"] += 1
        src = f"{key[0]}/{key[1]}"
        m["by_source"][src] = m["by_source"].get(src, 0) + 1

    for item in scan_tlog(data):
        if isinstance(item, Noise):
            noise_segments.append({"offset": item.offset, "length": item.length})
            continue
        records += 1
        if t0 is None:
            t0 = item.t_us
        t_last = item.t_us
        t_s = round((item.t_us - t0) / 1e6, 6)
        bad_before = c.bad_crc + c.bad_length + c.bad_header + c.bad_signature + c.unsigned_rejected
        unknown_before = c.unknown_id
        msgs = codec.decode(item.packet)
        hdr = frame_header(item.packet)
        if c.unknown_id > unknown_before and hdr is not None:
            unknown += 1
            key = (hdr[0], hdr[1])
            sysentry(key)["frames"] += 1
            sequence(key, item.packet)
            count(f"UNKNOWN_{hdr[2]}", key)
            if hdr[2] == MSG_ID_EVENT:
                ev = decode_px4_event(item.packet)
                if ev is not None:
                    timeline.append({"t_s": t_s, "sysid": key[0], "compid": key[1],
                                     "kind": "event", **ev})
        if not msgs:
            bad_after = c.bad_crc + c.bad_length + c.bad_header + c.bad_signature + c.unsigned_rejected
            if bad_after > bad_before or c.unknown_id == unknown_before:
                corrupt += 1
            continue
        for m in msgs:
            key = (m.get_srcSystem(), m.get_srcComponent())
            verified_sysids.add(key[0])
            name = m.get_type()
            s = sysentry(key)
            s["frames"] += 1
            if len(msgs) == 1:
                sequence(key, item.packet)
            count(name, key)
            base = {"t_s": t_s, "sysid": key[0], "compid": key[1]}
            tb = getattr(m, "time_boot_ms", None)
            if tb is not None:
                _boot_sample(boot.setdefault(key, {"boot": 0, "streams": {}}), name, int(tb),
                             base, reboots)
            if name == "HEARTBEAT":
                s["heartbeats"] += 1
                s["type"] = _enum_name("MAV_TYPE", m.type)
                s["autopilot"] = _enum_name("MAV_AUTOPILOT", m.autopilot)
                if m.autopilot == MAV_AUTOPILOT_INVALID:
                    continue
                autopilots.add(key)
                hb_times.setdefault(key, []).append((t_s, s["frames"]))
                _heartbeat_entries(m, base, hb_state.setdefault(key, {}), timeline)
            elif name == "LOCAL_POSITION_NED":
                _position_sample(alt.setdefault(key, {}), m, base,
                                 hb_state.get(key, {}).get("armed"), resets)
            elif name == "ODOMETRY":
                rc = getattr(m, "reset_counter", None)       # a MAVLink 2 extension field
                prev_rc = odo_resets.get(key)
                odo_resets[key] = rc
                if rc is not None and prev_rc is not None and rc != prev_rc:
                    resets.append({**base, "kind": "estimator_reset", "message": "ODOMETRY",
                                   "reset_counter_before": int(prev_rc),
                                   "reset_counter_after": int(rc)})
            elif name == "EXTENDED_SYS_STATE":
                if landed.get(key) != m.landed_state:
                    landed[key] = m.landed_state
                    timeline.append({**base, "kind": "landed_state",
                                     "landed_state": _enum_name("MAV_LANDED_STATE", m.landed_state)})
            elif name == "COMMAND_ACK":
                timeline.append({**base, "kind": "ack", "command": int(m.command),
                                 "name": _enum_name("MAV_CMD", m.command),
                                 "result": int(m.result),
                                 "result_name": _enum_name("MAV_RESULT", m.result),
                                 "target": f"{m.target_system}/{m.target_component}"})
            elif name in ("COMMAND_LONG", "COMMAND_INT"):
                timeline.append({**base, "kind": "command", "command": int(m.command),
                                 "name": _enum_name("MAV_CMD", m.command),
                                 "params": _fmt_params(m),
                                 "target": f"{m.target_system}/{m.target_component}"})
            elif name == "STATUSTEXT":
                timeline.append({**base, "kind": "statustext", "text": m.text,
                                 "severity": _enum_name("MAV_SEVERITY", m.severity)})
            elif name in SETPOINT_FIELDS:
                problems = setpoint_problems(m)
                if problems:
                    timeline.append({**base, "kind": "invalid_setpoint", "message": name,
                                     "problems": problems, "time_boot_ms": int(m.time_boot_ms)})

    duration_s = (t_last - t0) / 1e6 if records else 0.0
    noise_bytes = sum(seg["length"] for seg in noise_segments)
    # Only now, with the whole log read, is it known which system ids never sent a frame that
    # could be verified: their (unknown-id, unchecked) frames are noise, not systems.
    noise_keys = {k for k in systems if k[0] not in verified_sysids}
    noise_frames = sum(systems.pop(k)["frames"] for k in noise_keys)
    unknown -= noise_frames
    noise_srcs = {f"{k[0]}/{k[1]}" for k in noise_keys}
    for name in list(messages):
        m = messages[name]
        for src in noise_srcs & set(m["by_source"]):
            m["count"] -= m["by_source"].pop(src)
        if not m["count"]:
            del messages[name]
    timeline = [e for e in timeline if (e["sysid"], e["compid"]) not in noise_keys]
    t_end = round(duration_s, 6)
    gaps = [g for k in sorted(hb_times)
            for g in _link_gaps(k, hb_times[k], t_end, systems[k]["frames"])]
    reboots = [r for r in reboots if (r["sysid"], r["compid"]) in autopilots]
    timeline += [dict(e) for e in gaps + reboots + resets]
    timeline.sort(key=lambda e: e["t_s"])          # stable: same-time entries keep their order
    for m in messages.values():
        m["rate_hz"] = round(m["count"] / duration_s, 4) if duration_s > 0 else None
    return {
        "file": str(path),
        "bytes": len(data),
        "records": records,
        "start_us": t0,
        "duration_s": round(duration_s, 6),
        "systems": [systems[k] for k in sorted(systems)],
        "altitude": [{"sysid": k[0], "compid": k[1], **_altitude_summary(alt[k])}
                     for k in sorted(alt)],
        "link_gaps": gaps,
        "reboots": reboots,
        "estimator_resets": resets,
        "messages": dict(sorted(messages.items())),
        "corrupt_frames": corrupt,
        "unknown_frames": unknown,
        "noise_frames": noise_frames,
        "noise_bytes": noise_bytes,
        "noise_segments": noise_segments,
        "timeline": timeline,
    }


def _link_gaps(key, beats: list, t_end: float, frames_end: int) -> list[dict]:
    """Intervals longer than LINK_GAP_S between one autopilot's heartbeats (and after its last
    one, to the end of the log: ``end_s`` None). ``beats`` holds (t_s, frames of this source so
    far) at each heartbeat; ``other_frames`` counts the source's frames inside the gap."""
    out = []
    for (a, fa), nxt in zip(beats, beats[1:] + [None]):
        b, fb = (None, frames_end + 1) if nxt is None else nxt
        stop = t_end if b is None else b
        if stop - a > LINK_GAP_S:
            out.append({"t_s": a, "sysid": key[0], "compid": key[1], "kind": "link_gap",
                        "end_s": b, "length_s": round(stop - a, 6),
                        "to_end_of_log": b is None, "other_frames": fb - fa - 1})
    return out


def _boot_sample(st: dict, name: str, tb_ms: int, base: dict, reboots: list) -> None:
    """One time_boot_ms of one source. Each message stream (source, message name) is monotonic
    while the system runs (streams are not monotonic against each other: PX4 stamps
    ATTITUDE_TARGET up to 1.7 s behind ATTITUDE), so a stream going back is a reboot; the other
    streams that go back after it belong to the same reboot."""
    streams = st["streams"]
    prev = streams.get(name)
    if prev is not None and tb_ms < prev[0]:
        if prev[1] == st["boot"]:                    # first stream to go back: a new boot
            st["boot"] += 1
            before = max(v for v, b in streams.values() if b == prev[1])
            reboots.append({**base, "kind": "reboot", "message": name, "time_boot_ms_before": before,
                            "time_boot_ms_after": tb_ms})
    streams[name] = (tb_ms, st["boot"])


def _position_sample(a: dict, m, base: dict, armed: bool | None, resets: list) -> None:
    """One LOCAL_POSITION_NED: detects estimator resets (see RESET_JUMP_M) and keeps the height
    (-z) per segment between resets and stitched across them (each reset's unexplained z jump
    removed, so the stitched height is in the first segment's frame)."""
    pos = (float(m.x), float(m.y), float(m.z))
    vel = (float(m.vx), float(m.vy), float(m.vz))
    if not a:
        a.update(segments=[], z_offset_m=0.0, samples=[])
    if not _finite(*pos):
        return
    tb = int(m.time_boot_ms)
    t_s = base["t_s"]
    prev = a.get("_prev")
    if prev is None:
        start = "log start"
    else:
        ppos, pvel, ptb = prev
        dt = (tb - ptb) / 1000.0
        start = None
        if dt < 0:
            start = "reboot"                         # a new estimator: nothing to stitch
        else:
            # the step less what the mean velocity explains (nothing, if a velocity is not finite)
            jump = [p1 - p0 - ((v0 + v1) / 2 * dt if _finite(v0, v1) else 0.0)
                    for p0, p1, v0, v1 in zip(ppos, pos, pvel, vel)]
            lim = RESET_JUMP_M + RESET_ACCEL_M_S2 * dt * dt
            jumped = [abs(j) > lim for j in jump]
            if any(jumped):
                start = "estimator reset"
                if jumped[2]:
                    a["z_offset_m"] += jump[2]
                resets.append({**base, "kind": "estimator_reset", "message": "LOCAL_POSITION_NED", "time_boot_ms": tb,
                               "dt_s": round(dt, 6), "limit_m": round(lim, 6),
                               "jump_m": [round(j, 4) if k else 0.0
                                          for j, k in zip(jump, jumped)]})
    a["_prev"] = (pos, vel, tb)
    up_m = -pos[2]
    if start is not None:
        a["segments"].append({"t_start_s": t_s, "start": start, "samples": 0,
                              "up_m_first": up_m, "up_m_min": up_m, "up_m_max": up_m,
                              "t_max_s": t_s})
    seg = a["segments"][-1]
    seg["samples"] += 1
    seg["t_end_s"], seg["up_m_last"] = t_s, up_m
    seg["up_m_min"] = min(seg["up_m_min"], up_m)
    if up_m > seg["up_m_max"]:
        seg["up_m_max"], seg["t_max_s"] = up_m, t_s
    a["samples"].append((t_s, up_m + a["z_offset_m"], bool(armed)))


def _altitude_summary(a: dict) -> dict:
    """Height above the first segment's origin (stitched across estimator resets): first,
    highest, and the climb from the height at the first armed sample to the highest after it;
    then the raw per-segment figures (each in its own estimator frame)."""
    out = {"source": "LOCAL_POSITION_NED", **dict.fromkeys((
        "up_m_first", "up_m_max", "t_max_s", "up_m_at_first_arm", "t_first_arm_s",
        "climb_after_arm_m", "t_climb_max_s"))}
    samples = a["samples"]                     # (t_s, up_m, armed); max() keeps the first
    if samples:
        out["up_m_first"] = samples[0][1]
        out["t_max_s"], out["up_m_max"], _ = max(samples, key=lambda r: r[1])
    i = next((i for i, (_, _, armed) in enumerate(samples) if armed), None)
    if i is not None:
        t_s, base = samples[i][:2]
        out["up_m_at_first_arm"], out["t_first_arm_s"] = base, t_s
        t_s, up_m, _ = max(samples[i:], key=lambda r: r[1] - base)
        out["climb_after_arm_m"], out["t_climb_max_s"] = up_m - base, t_s
    out["resets"] = sum(seg["start"] == "estimator reset" for seg in a["segments"])
    out["segments"] = a["segments"]
    return out


def _heartbeat_entries(m, base: dict, st: dict, timeline: list) -> None:
    armed = px4_modes.heartbeat_armed(m.base_mode)
    if armed != st.get("armed", False):          # (the first heartbeat: only an arm is news)
        timeline.append({**base, "kind": "arm" if armed else "disarm"})
    st["armed"] = armed
    mode = px4_modes.heartbeat_mode(m.base_mode, m.custom_mode)
    mkey = (mode, int(m.custom_mode))
    if st.get("mode") != mkey:
        st["mode"] = mkey
        entry = {**base, "kind": "mode", "custom_mode": int(m.custom_mode),
                 "base_mode": int(m.base_mode)}
        if mode is None:
            entry.update(main_mode=None, sub_mode=None, mode="UNKNOWN (no CUSTOM_MODE_ENABLED)")
        else:
            entry.update(main_mode=mode.main, sub_mode=mode.sub, mode=mode.name)
        timeline.append(entry)
    if st.get("status") != m.system_status:
        st["status"] = m.system_status
        timeline.append({**base, "kind": "system_status", "status": int(m.system_status),
                         "name": _enum_name("MAV_STATE", m.system_status)})


def armed_spells(summary: dict, sysid: int, compid: int = 1) -> list[tuple[float, float | None]]:
    """(arm t_s, disarm t_s or None) pairs of one vehicle, from the timeline."""
    spells = []
    start = None
    for e in summary["timeline"]:
        if (e["sysid"], e["compid"]) != (sysid, compid):
            continue
        if e["kind"] == "arm":
            start = e["t_s"]
        elif e["kind"] == "disarm" and start is not None:
            spells.append((start, e["t_s"]))
            start = None
    if start is not None:
        spells.append((start, None))
    return spells


# timeline kinds whose text is their fields in a template
_DESCRIBE = {
    "mode": "mode {mode} (main {main_mode}, sub {sub_mode}, base_mode {base_mode})",
    "system_status": "system_status {name}",
    "landed_state": "landed_state {landed_state}",
    "ack": "ACK {name} ({command}) -> {result_name} to {target}",
    "statustext": "STATUSTEXT [{severity}] {text}",
    "event": "EVENT id 0x{event_id:08x} [{log_level}] seq {sequence}",
    "reboot": "REBOOT: {message}.time_boot_ms {time_boot_ms_before} -> {time_boot_ms_after}",
}


def describe(e: dict) -> str:
    """One line of human text for a timeline entry."""
    k = e["kind"]
    if k in _DESCRIBE:
        return _DESCRIBE[k].format(**e)
    if k == "command":
        ps = ", ".join("nan" if p is None else f"{p:g}" for p in e["params"])
        return f"command {e['name']} ({e['command']}) [{ps}] to {e['target']}"
    if k == "invalid_setpoint":
        return f"INVALID {e['message']}: {'; '.join(e['problems'])}"
    if k == "link_gap":
        end = "the end of the log" if e["end_s"] is None else f"{e['end_s']:.3f} s"
        return (f"LINK GAP: no heartbeat for {e['length_s']:.2f} s (until {end}; "
                f"{e['other_frames']} other frames from it meanwhile)")
    if k == "estimator_reset" and e["message"] == "ODOMETRY":
        return (f"ESTIMATOR RESET: ODOMETRY.reset_counter {e['reset_counter_before']} -> "
                f"{e['reset_counter_after']}")
    if k == "estimator_reset":
        j = ", ".join(f"{v:+.2f}" for v in e["jump_m"])
        return f"ESTIMATOR RESET: LOCAL_POSITION_NED jump [{j}] m over {e['dt_s']:.3f} s"
    return k


def _entry_line(e: dict) -> str:
    return f"  {e['t_s']:9.3f}  {e['sysid']:>3d}/{e['compid']:<3d} {describe(e)}"


def format_summary(s: dict, *, max_timeline: int | None = None) -> str:
    lines = [f"{s['file']}: {s['records']} records over {s['duration_s']:.1f} s, "
             f"{s['corrupt_frames']} corrupt frames, {s['unknown_frames']} unknown-id frames, "
             f"{s['noise_frames']} noise frames, {s['noise_bytes']} noise bytes", "", "systems:"]
    lines.append(f"  {'sys/comp':9s} {'frames':>7s} {'lost':>5s} {'hb':>5s}  type / autopilot")
    for sy in s["systems"]:
        lines.append(f"  {sy['sysid']:>3d}/{sy['compid']:<5d} {sy['frames']:>7d} {sy['seq_lost']:>5d} "
                     f"{sy['heartbeats']:>5d}  "
                     f"{sy['type'] or '-'} / {sy['autopilot'] or '-'}")
    lines += ["", "messages:", f"  {'name':32s} {'count':>7s} {'rate_hz':>9s}  sources"]
    for name, m in sorted(s["messages"].items(), key=lambda kv: -kv[1]["count"]):
        rate = "-" if m["rate_hz"] is None else f"{m['rate_hz']:.2f}"
        srcs = " ".join(f"{k}:{v}" for k, v in m["by_source"].items())
        lines.append(f"  {name:32s} {m['count']:>7d} {rate:>9s}  {srcs}")
    for a in s["altitude"]:
        climb = ("-" if a["climb_after_arm_m"] is None else
                 f"{a['climb_after_arm_m']:.2f} m after the first arm (highest at {a['t_climb_max_s']:.2f} s)")
        if a["up_m_first"] is None:
            continue
        lines += ["", f"altitude of {a['sysid']}/{a['compid']} ({a['source']}, stitched across "
                      f"{a['resets']} estimator resets): first {a['up_m_first']:.2f} m, "
                      f"highest {a['up_m_max']:.2f} m at {a['t_max_s']:.2f} s, climb {climb}"]
        if len(a["segments"]) > 1:
            for g in a["segments"]:
                lines.append(f"  segment from {g['t_start_s']:.2f} s ({g['start']}) to "
                             f"{g['t_end_s']:.2f} s: {g['samples']} samples, height (own frame) "
                             f"first {g['up_m_first']:.2f}, min {g['up_m_min']:.2f}, "
                             f"max {g['up_m_max']:.2f}, last {g['up_m_last']:.2f} m")
    for title, rows in (("link gaps (no autopilot heartbeat for more than "
                         f"{LINK_GAP_S:g} s)", s["link_gaps"]),
                        ("reboots (time_boot_ms going back)", s["reboots"]),
                        ("estimator resets (LOCAL_POSITION_NED jumps, ODOMETRY.reset_counter steps)",
                         s["estimator_resets"])):
        lines += ["", f"{title}: {len(rows) or 'none'}"] + [_entry_line(e) for e in rows]
    tl = s["timeline"]
    lines += ["", f"timeline ({len(tl)} entries):"]
    shown = tl if max_timeline is None else tl[:max_timeline]
    lines += [_entry_line(e) for e in shown]
    if len(shown) < len(tl):
        lines.append(f"  ... {len(tl) - len(shown)} more (use --json or --max-timeline)")
    return "\n".join(lines)
