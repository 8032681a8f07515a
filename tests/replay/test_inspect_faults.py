"""offboard inspect on damaged copies of the real logs: radio noise, a link gap, a reboot and an
estimator reset, each spliced into a clean real log by the generator below (seeded, built in
tmp_path, never committed). The clean logs have none of these (asserted first), so every
finding on a damaged copy is the one spliced in."""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from offboard import cli
from offboard.logtools import Record, frame_header, inspect_tlog, scan_tlog

DATA = Path(__file__).resolve().parents[1] / "data"
REAL = DATA / "px4_quad_real_manual_offboard-rejected_2020-06-12.tlog"
SITL = DATA / "px4_sih_sitl_offboard_attitude.tlog"
MAV1 = DATA / "px4_quad_bench_mavlink1_2014-11-18.tlog"
SEED = 15


# --------------------------------------------------------------- the generator
def read_records(path: Path) -> list[tuple[int, bytes]]:
    return [(r.t_us, r.packet) for r in scan_tlog(path.read_bytes()) if isinstance(r, Record)]


def reencode(packet: bytes, **fields) -> bytes:
    """The same frame (version, sequence, source ids) with some fields changed, CRC recomputed
    by pymavlink."""
    msg = mavlink2.MAVLink(None).decode(bytearray(packet))
    for k, v in fields.items():
        setattr(msg, k, v)
    sysid, compid, _ = frame_header(packet)
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = packet[4] if packet[0] == 0xFD else packet[2]
    return bytes(msg.pack(mav, force_mavlink1=packet[0] == 0xFE))


def t_of(records, t_s: float) -> int:
    return records[0][0] + int(t_s * 1e6)


def drop_window(records, t_from_s: float, t_to_s: float):
    """A link gap: every record in [t_from_s, t_to_s) from the first record is lost."""
    a, b = t_of(records, t_from_s), t_of(records, t_to_s)
    return [(t, p) for t, p in records if not a <= t < b]


def reboot_after(records, sysid: int, t_s: float, restart_ms: int = 500):
    """The vehicle reboots at t_s: its time_boot_ms from then on restarts near restart_ms."""
    t_cut = t_of(records, t_s)
    out, shift = [], None
    for t, p in records:
        h = frame_header(p)
        if t >= t_cut and h[0] == sysid and h[2] in mavlink2.mavlink_map:
            msg = mavlink2.MAVLink(None).decode(bytearray(p))
            if hasattr(msg, "time_boot_ms"):
                if shift is None:
                    shift = msg.time_boot_ms - restart_ms
                p = reencode(p, time_boot_ms=max(0, msg.time_boot_ms - shift))
        out.append((t, p))
    return out


def reset_after(records, sysid: int, t_s: float, dxyz_m):
    """An estimator reset at t_s: LOCAL_POSITION_NED x/y/z offset by dxyz_m from then on."""
    t_cut = t_of(records, t_s)
    out = []
    for t, p in records:
        h = frame_header(p)
        if t >= t_cut and h[0] == sysid and h[2] == mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            m = mavlink2.MAVLink(None).decode(bytearray(p))
            p = reencode(p, x=m.x + dxyz_m[0], y=m.y + dxyz_m[1], z=m.z + dxyz_m[2])
        out.append((t, p))
    return out


UNKNOWN_IDS = [i for i in range(1, 0xFFFFFF) if i not in mavlink2.mavlink_map][:5000:7]
UNKNOWN_IDS_V1 = [i for i in range(256) if i not in mavlink2.mavlink_map]


def noise_frame(rng: random.Random, sysid: int) -> bytes:
    """A frame with valid-looking framing from radio noise: unknown id, random payload/CRC."""
    n = rng.randrange(0, 40)
    payload = bytes(rng.randrange(256) for _ in range(n + 2))          # + 2 CRC bytes
    if rng.random() < 0.7:
        mid = rng.choice(UNKNOWN_IDS)
        return bytes([0xFD, n, 0, 0, rng.randrange(256), sysid, rng.randrange(256),
                      mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16]) + payload
    return bytes([0xFE, n, rng.randrange(256), sysid, rng.randrange(256),
                  rng.choice(UNKNOWN_IDS_V1)]) + payload


def with_noise(records, rng: random.Random, *, every: int = 40) -> tuple[bytes, dict]:
    """The .tlog bytes with radio noise spliced in between records: random bytes, noise frames
    (unknown ids) from system ids that never send anything else, frames of a known id whose CRC
    is wrong, and truncated copies of real frames. Returns (bytes, what was spliced)."""
    real_sysids = {frame_header(p)[0] for _, p in records}
    pool = [s for s in range(1, 255) if s not in real_sysids]
    spliced = {"noise_frames": 0, "noise_sysids": set(), "bad_crc": 0, "truncated": 0,
               "random_bytes": 0}
    out = bytearray()
    for i, (t, p) in enumerate(records):
        if i and i % every == 0:
            kind = rng.randrange(4)
            if kind == 0:
                junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 30)))
                out += junk
                spliced["random_bytes"] += len(junk)
            elif kind == 1:
                sysid = rng.choice(pool)
                spliced.setdefault("at", []).append(len(out))
                out += t.to_bytes(8, "big") + noise_frame(rng, sysid)
                spliced["noise_frames"] += 1
                spliced["noise_sysids"].add(sysid)
            elif kind == 2:
                hb = mavlink2.MAVLink(None, srcSystem=rng.choice(pool), srcComponent=1)
                bad = bytearray(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(hb))
                bad[-1] ^= 0x5A                                            # CRC wrong
                out += t.to_bytes(8, "big") + bytes(bad)
                spliced["bad_crc"] += 1
            else:
                q = records[rng.randrange(len(records))][1]
                out += t.to_bytes(8, "big") + q[:rng.randrange(1, len(q) - 1)]
                spliced["truncated"] += 1
        out += t.to_bytes(8, "big") + p
    return bytes(out), spliced


def write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def tlog_bytes(records) -> bytes:
    return b"".join(t.to_bytes(8, "big") + p for t, p in records)


def inspect_records(tmp_path: Path, name: str, records) -> dict:
    return inspect_tlog(write(tmp_path, name, tlog_bytes(records)))


def systems(summary) -> set:
    return {(s["sysid"], s["compid"]) for s in summary["systems"]}


def lpn_resets(summary) -> list:
    return [e for e in summary["estimator_resets"] if e["message"] == "LOCAL_POSITION_NED"]


def counts(summary) -> dict:
    return {k: v["by_source"] for k, v in summary["messages"].items()}


# --------------------------------------------------------------- the clean logs have none of it
@pytest.mark.parametrize("path", [REAL, SITL, MAV1], ids=lambda p: p.name[:20])
def test_clean_logs_have_no_noise_reboot_or_reset(path):
    s = inspect_tlog(path)
    assert s["noise_frames"] == 0 and s["corrupt_frames"] == 0
    assert s["reboots"] == [] and lpn_resets(s) == []


def test_clean_real_log_link_gaps():
    """The real 2020 vehicle's own gaps: 8-11 s without a heartbeat before each arming (a
    handful of its other frames got through meanwhile). The SITL log has none."""
    gaps = inspect_tlog(REAL)["link_gaps"]
    assert [(g["sysid"], g["compid"]) for g in gaps] == [(1, 1)] * 3
    assert [g["t_s"] for g in gaps] == pytest.approx([129.79, 277.78, 300.78], abs=0.01)
    assert [g["length_s"] for g in gaps] == pytest.approx([8.0, 11.0, 11.0], abs=0.02)
    assert all(0 < g["other_frames"] < 30 and not g["to_end_of_log"] for g in gaps)
    assert inspect_tlog(SITL)["link_gaps"] == []


def test_mavlink1_vehicle_on_component_241_goes_silent():
    s = inspect_tlog(MAV1)
    assert systems(s) == {(1, 241), (255, 0)}
    (gap,) = s["link_gaps"]
    assert (gap["sysid"], gap["compid"], gap["to_end_of_log"], gap["end_s"]) == (1, 241, True, None)
    assert gap["t_s"] < 0.05 and gap["length_s"] == pytest.approx(59.8, abs=0.05)
    assert [e["kind"] for e in s["timeline"]].count("link_gap") == 1


# --------------------------------------------------------------- one fault at a time
@pytest.mark.parametrize("path", [REAL, SITL, MAV1], ids=lambda p: p.name[:20])
def test_radio_noise_is_not_systems(tmp_path, path):
    clean = inspect_tlog(path)
    recs = read_records(path)
    data, spliced = with_noise(recs, random.Random(SEED), every=max(3, len(recs) // 60))
    assert len(spliced["noise_sysids"]) >= 5 and spliced["truncated"] >= 3
    s = inspect_tlog(write(tmp_path, "noisy.tlog", data))
    assert systems(s) == systems(clean)
    assert s["noise_frames"] == spliced["noise_frames"]
    assert s["unknown_frames"] == clean["unknown_frames"]
    # nothing of the clean log is lost: a truncated frame swallows no record after it
    assert s["records"] - s["noise_frames"] - s["corrupt_frames"] == clean["records"]
    assert counts(s) == counts(clean)
    assert s["corrupt_frames"] == spliced["bad_crc"]
    assert s["link_gaps"] == clean["link_gaps"]
    assert not any(e["sysid"] in spliced["noise_sysids"] for e in s["timeline"])


def test_noise_system_later_verified_is_a_system(tmp_path):
    """The noise decision is taken at the end: an id whose first frames are unverifiable is a
    system if it sends a CRC-checked frame later in the log."""
    recs = read_records(SITL)
    rng = random.Random(SEED)
    late = mavlink2.MAVLink(None, srcSystem=77, srcComponent=1)
    hb = bytes(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(late))
    recs = (recs[:10] + [(recs[10][0], noise_frame(rng, 77))] + recs[10:]
            + [(recs[-1][0] + 1000, hb)])
    s = inspect_records(tmp_path, "late.tlog", recs)
    assert (77, 1) in systems(s)
    assert s["noise_frames"] == 0
    assert s["unknown_frames"] == inspect_tlog(SITL)["unknown_frames"] + 1


def test_heartbeat_gap_reported(tmp_path):
    recs = drop_window(read_records(SITL), 15.0, 20.0)
    s = inspect_records(tmp_path, "gap.tlog", recs)
    (gap,) = s["link_gaps"]
    assert (gap["sysid"], gap["compid"]) == (4, 1)
    assert 14.0 <= gap["t_s"] < 15.0 and 20.0 < gap["end_s"] <= 21.0
    assert gap["length_s"] == pytest.approx(gap["end_s"] - gap["t_s"], abs=1e-6)
    assert 5.0 < gap["length_s"] < 7.0
    t0 = recs[0][0]
    assert gap["other_frames"] == sum(                   # vehicle frames outside the dropped 5 s
        1 for t, p in recs if frame_header(p)[:2] == (4, 1)
        and gap["t_s"] < (t - t0) / 1e6 < gap["end_s"])
    (entry,) = [e for e in s["timeline"] if e["kind"] == "link_gap"]
    assert entry["t_s"] == gap["t_s"]
    assert lpn_resets(s) == [] and s["reboots"] == []     # 5 s without samples is no reset


def test_reboot_reported(tmp_path):
    recs = reboot_after(read_records(SITL), 4, 16.0)
    s = inspect_records(tmp_path, "reboot.tlog", recs)
    (rb,) = s["reboots"]
    assert (rb["sysid"], rb["compid"]) == (4, 1)
    assert rb["t_s"] == pytest.approx(16.0, abs=0.05)
    assert rb["time_boot_ms_before"] > 15_000 and rb["time_boot_ms_after"] < 1_000
    assert [e["t_s"] for e in s["timeline"] if e["kind"] == "reboot"] == [rb["t_s"]]
    (alt,) = s["altitude"]
    assert [g["start"] for g in alt["segments"]] == ["log start", "reboot"]
    assert lpn_resets(s) == []


def test_estimator_reset_does_not_make_a_climb(tmp_path):
    """A 20 m z reset (and 3 m / -2 m in x / y) while hovering at 1.4 m: no 20 m climb."""
    clean = inspect_tlog(SITL)["altitude"][0]
    recs = reset_after(read_records(SITL), 4, 16.0, (3.0, -2.0, -20.0))
    s = inspect_records(tmp_path, "reset.tlog", recs)
    (rs,) = lpn_resets(s)
    assert rs["t_s"] == pytest.approx(16.0, abs=0.05) and (rs["sysid"], rs["compid"]) == (4, 1)
    assert rs["jump_m"] == pytest.approx([3.0, -2.0, -20.0], abs=0.05)
    (alt,) = s["altitude"]
    assert alt["resets"] == 1
    assert alt["climb_after_arm_m"] == pytest.approx(clean["climb_after_arm_m"], abs=0.05)
    assert alt["up_m_max"] == pytest.approx(clean["up_m_max"], abs=0.05)
    first, second = alt["segments"]
    assert (first["start"], second["start"]) == ("log start", "estimator reset")
    assert first["up_m_max"] < 2.5 and second["up_m_min"] > 19.0       # raw, each its own frame
    assert [e["message"] for e in s["timeline"] if e["kind"] == "estimator_reset"].count(
        "LOCAL_POSITION_NED") == 1
    assert s["reboots"] == [] and s["link_gaps"] == []


# --------------------------------------------------------------- all at once, through the CLI
def test_cli_json_on_noisy_damaged_log(tmp_path, capsys):
    recs = read_records(SITL)
    recs = reset_after(recs, 4, 26.0, (0.0, 0.0, -20.0))
    recs = reboot_after(recs, 4, 30.0)
    recs = drop_window(recs, 15.0, 20.0)
    data, spliced = with_noise(recs, random.Random(SEED + 1), every=200)
    path = write(tmp_path, "everything.tlog", data)
    assert cli.main(["inspect", str(path), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert systems(s) == {(4, 1), (245, 191)}
    assert s["noise_frames"] == spliced["noise_frames"] > 0
    (gap,) = s["link_gaps"]
    assert 14.0 <= gap["t_s"] < 15.0 and gap["end_s"] > 20.0
    assert [round(r["t_s"]) for r in s["reboots"]] == [30]
    assert [round(r["t_s"]) for r in lpn_resets(s)] == [26]
    assert s["altitude"][0]["up_m_max"] < 2.5
    kinds = {e["kind"] for e in s["timeline"]}
    assert {"link_gap", "reboot", "estimator_reset"} <= kinds
    assert cli.main(["inspect", str(path)]) == 0
    text = capsys.readouterr().out
    assert "LINK GAP" in text and "REBOOT" in text and "ESTIMATOR RESET" in text
    assert "noise frames" in text
