"""Golden replays: flights recorded from the project's own demo (tests/data/golden, regenerated
by tests/data/make_recordings.py) replayed through a fresh daemon core must reproduce every
setpoint bit for bit; a changed gain is reported per field with a non-zero exit; and a flight
recorded just now over real UDP replays identically too (the live adapter's time rules)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from offboard import cli
from offboard.config import load_config
from offboard.logtools import inspect_tlog
from offboard.replay import read_time_base, replay_daemon_flight

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden"
NAMES = ("hover", "step")


def replay(name, overrides=()):
    d = GOLDEN / name
    cfg = load_config(str(d / "config.yaml"), list(overrides))
    return replay_daemon_flight(cfg, (d / "flight.tlog").read_bytes(),
                                time_base_us=read_time_base(d / "flight.tlog"))


@pytest.mark.parametrize("name", NAMES)
def test_golden_flight_replays_bit_identically(name):
    r = replay(name)
    c = r.comparison
    assert c.bit_identical, c.report()
    assert c.setpoints_recorded == c.matched > 300
    assert c.other_identical, c.report()              # heartbeats and commands too
    assert c.other_recorded.get("COMMAND_LONG", 0) >= 4
    assert r.exit_code == 0 and r.reason == "landed and disarmed"
    m = json.loads((GOLDEN / name / "metrics.json").read_text())
    assert m["daemon"]["exit_code"] == 0
    assert r.core.setpoints_sent == m["daemon"]["setpoints_sent"] == c.setpoints_recorded


@pytest.mark.parametrize("name", NAMES)
def test_golden_flight_small_and_readable(name):
    tlog = GOLDEN / name / "flight.tlog"
    assert tlog.stat().st_size < 300_000
    s = inspect_tlog(tlog)
    assert s["corrupt_frames"] == 0 and s["noise_bytes"] == 0
    modes = [e["mode"] for e in s["timeline"] if e["kind"] == "mode" and e["compid"] == 1]
    assert "OFFBOARD" in modes and modes[-1] in ("AUTO.LAND", "OFFBOARD", "AUTO.LOITER")
    kinds = [e["kind"] for e in s["timeline"] if e["compid"] == 1]
    assert kinds.count("arm") == 1 and kinds.count("disarm") == 1
    assert not [e for e in s["timeline"] if e["kind"] == "invalid_setpoint"]


def test_changed_gain_reports_difference_and_exits_nonzero(capsys):
    tlog = str(GOLDEN / "step" / "flight.tlog")
    rc = cli.main(["replay", tlog, "--set", "position_controller.c1=[6.0,6.0,6.0]"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "beyond tolerance 0" in out and "first difference:" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines()
            if line.startswith("  ") and len(line.split()) >= 5}
    assert int(rows["thrust"][2]) > 0 and float(rows["thrust"][3]) > 1e-4
    assert int(rows["type_mask"][2]) == 0                 # structure unchanged
    # the same replay as JSON, with a tolerance above its largest difference: exit 0
    rc = cli.main(["replay", tlog, "--set", "position_controller.c1=[6.0,6.0,6.0]", "--json"])
    j = json.loads(capsys.readouterr().out)
    assert rc == 1 and not j["bit_identical"] and j["max_abs_diff"] > 0
    rc = cli.main(["replay", tlog, "--set", "position_controller.c1=[6.0,6.0,6.0]",
                   "--tolerance", str(j["max_abs_diff"] * 1.01)])
    assert rc == 0 and "within tolerance" in capsys.readouterr().out


def test_replay_cli_recorded_config_exits_zero(capsys):
    assert cli.main(["replay", str(GOLDEN / "hover" / "flight.tlog")]) == 0
    out = capsys.readouterr().out
    assert "setpoints: bit-identical" in out and "payloads identical" in out


def test_replay_cli_errors(tmp_path, capsys):
    assert cli.main(["replay", str(tmp_path / "none.tlog")]) == 2
    (tmp_path / "flight.tlog").write_bytes((GOLDEN / "hover" / "flight.tlog").read_bytes())
    assert cli.main(["replay", str(tmp_path / "flight.tlog")]) == 2      # no config.yaml beside
    assert "no configuration" in capsys.readouterr().err
    # without metrics.json the start time is unknown (udpin: the start heartbeat was not sent)
    (tmp_path / "config.yaml").write_text((GOLDEN / "hover" / "config.yaml").read_text())
    assert cli.main(["replay", str(tmp_path / "flight.tlog")]) == 2
    assert "start time is unknown" in capsys.readouterr().err


def test_fresh_demo_flight_replays_bit_identically(tmp_path):
    """Record a short demo now (real UDP, lockstep) and replay it."""
    sys.path.insert(0, str(GOLDEN.parent))
    try:
        import make_recordings as mk
    finally:
        sys.path.pop(0)
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "offboard.cli", "demo", "--out", str(run), "--no-plots", "--quiet"]
    for ov in mk.COMMON + mk.SCENARIOS["hover"] + ["daemon.track_vehicle_s=1"]:
        cmd += ["--set", ov]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stdout + r.stderr
    rc = subprocess.run([sys.executable, "-m", "offboard.cli", "replay", str(run / "flight.tlog")],
                        capture_output=True, text=True, timeout=60)
    assert rc.returncode == 0, rc.stdout + rc.stderr
    assert "setpoints: bit-identical" in rc.stdout and "payloads identical" in rc.stdout
