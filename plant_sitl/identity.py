"""What the SITL says it is in AUTOPILOT_VERSION: the PX4 release it mirrors and the
MAVLink protocol capabilities it really implements.

``IMPLEMENTED`` is the one table of capabilities: a bit is claimed only when the SITL
implements it. Whoever implements rally points (MISSION_RALLY), MISSION_ITEM (MISSION_FLOAT)
or FTP adds the name here, with the tests that prove it.

``flight_sw_version`` is PX4's encoding of its git tag (``src/lib/version/version.c``,
``version_tag_to_number``): major << 24 | minor << 16 | patch << 8 | type, with type 0 dev,
64 alpha, 128 beta, 192 release candidate, 255 release. The SITL mirrors the behaviour of
PX4 main of 2026-03-02 (commit 02e73e3b6f48, after v1.17.0-beta1: the shared recordings),
whose tag ``v1.17.0-beta1-<n>-g02e73e3b6f48`` encodes to 1.17.0 beta = 0x01110080.
(The recording itself says 0.0.0: it was built from an untagged mirror.)
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as M

# MAV_PROTOCOL_CAPABILITY by name without its prefix (pymavlink's enum), e.g. "FTP": 32
CAPABILITY_BITS = {e.name.removeprefix("MAV_PROTOCOL_CAPABILITY_"): bit
                   for bit, e in M.enums["MAV_PROTOCOL_CAPABILITY"].items()
                   if not e.name.endswith("_ENUM_END")}
# what the SITL implements (genuine PX4 main claims 0xE8FF: the ones missing here are
# MISSION_FLOAT, FTP and MISSION_RALLY). MISSION_INT and MISSION_FENCE: the mission protocol
# for the mission and the geofence (plant_sitl/mission.py, tests/sitl/test_mission_protocol.py).
# SET_POSITION_TARGET_GLOBAL_INT is taken (server.py) but, as PX4 main, not claimed.
IMPLEMENTED = ("PARAM_FLOAT", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE",
               "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "FLIGHT_TERMINATION",
               "MAVLINK2", "MISSION_FENCE")


def capabilities(names=IMPLEMENTED) -> int:
    out = 0
    for n in names:
        out |= CAPABILITY_BITS[n]
    return out


CAPABILITIES = capabilities()

_DEV, _ALPHA, _BETA, _RC, _RELEASE = 0, 64, 128, 192, 255


def px4_version_number(tag: str) -> int:
    """PX4's ``version_tag_to_number`` of a git tag (``git describe``), e.g.
    ``v1.14.0`` -> 0x010E00FF, ``v1.17.0-beta1-52-gabcdef0`` -> 0x01110080."""
    dashes = tag.count("-")
    points = tag.count(".")
    ftype = _RELEASE
    for i, ch in enumerate(tag):
        nxt = tag[i + 1] if i + 1 < len(tag) else ""
        if ch == "r" and nxt == "c":
            ftype = _RC
        elif ch == "p":
            ftype = _ALPHA
        elif ch == "t":
            ftype = _DEV if nxt == "y" else _BETA
        elif ch == "v" and i > 0:
            ftype = _DEV
    if (dashes == 1 and points == 2 and ftype == _RELEASE) or (dashes == 2 and points == 2) \
            or (dashes in (3, 4) and points == 4):
        ftype = _DEV
    numbers: list[int] = []
    buf = -1
    for ch in tag:
        if len(numbers) > 2:
            break
        if ch.isdigit():
            buf = (0 if buf < 0 else buf) * 10 + int(ch)
        else:
            if buf >= 0:
                numbers.append(buf)
            buf = -1
    if buf >= 0 and len(numbers) <= 2:
        numbers.append(buf)
    if len(numbers) != 3:
        return 0
    major, minor, patch = (n & 0xFF for n in numbers)
    return major << 24 | minor << 16 | patch << 8 | ftype


MIRRORED_PX4_TAG = "v1.17.0-beta1"          # PX4 main of 2026-03-02, 02e73e3b6f48
FLIGHT_SW_VERSION = px4_version_number(MIRRORED_PX4_TAG)
