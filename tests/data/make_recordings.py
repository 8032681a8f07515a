#!/usr/bin/env python3
"""Regenerate the golden recordings under tests/data/golden/ from the project's own demo.

    .venv/bin/python tests/data/make_recordings.py            # all
    .venv/bin/python tests/data/make_recordings.py hover      # one

Each recording is one ``offboard demo`` (lockstep, the bundled SITL over loopback UDP) of a
short scenario set with ``--set`` on configs/flight.yaml, of which the run directory's
``flight.tlog`` (every packet in and out), ``config.yaml`` (the effective configuration) and
``metrics.json`` (its ``daemon.time_base_us`` is the daemon's time 0 for the replay) are kept.
Short flights keep each tlog under ~300 kB. tests/replay/test_golden.py replays them: the
daemon's core must reproduce every recorded setpoint bit for bit. Regenerate them (and commit)
whenever the daemon's behaviour changes on purpose.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "golden"

# short flights: quick boot, a 1 m take-off, a brief tracking phase, a quick landing
COMMON = [
    "daemon.prime_vehicle_s=0.5", "daemon.takeoff_vehicle_s=1.5", "daemon.metrics_start_s=0.5",
    "sitl.arming_refused_after_boot_s=0.5", "sitl.px4.COM_DISARM_LAND=0.5",
    "sitl.px4.LNDMC_TRIG_TIME=0.3", "sitl.px4.MPC_LAND_SPEED=1.5",
]
SCENARIOS = {
    "hover": ["scenario.trajectory.name=hover", "scenario.trajectory.hover.position_m=[0,0,1]",
              "daemon.track_vehicle_s=2"],
    "step": ["scenario.trajectory.name=step", "scenario.trajectory.step.start_m=[0,0,1]",
             "scenario.trajectory.step.end_m=[0.5,0,1]", "scenario.trajectory.step.step_time_s=0.5",
             "daemon.track_vehicle_s=2.5"],
}
KEEP = ("flight.tlog", "config.yaml", "metrics.json")
MAX_TLOG_BYTES = 320_000


def record(name: str) -> Path:
    overrides = COMMON + SCENARIOS[name]
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / name
        cmd = [sys.executable, "-m", "offboard.cli", "demo", "--out", str(run), "--no-plots",
               "--quiet"]
        for ov in overrides:
            cmd += ["--set", ov]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise SystemExit(f"{name}: offboard demo exited {r.returncode}\n{r.stdout}\n{r.stderr}")
        size = (run / "flight.tlog").stat().st_size
        if size > MAX_TLOG_BYTES:
            raise SystemExit(f"{name}: flight.tlog is {size} bytes (> {MAX_TLOG_BYTES}); shorten it")
        dest = GOLDEN / name
        dest.mkdir(parents=True, exist_ok=True)
        for f in KEEP:
            shutil.copy2(run / f, dest / f)
        (dest / "overrides.txt").write_text("\n".join(overrides) + "\n")
    print(f"{name}: {dest} ({size} bytes of flight.tlog)")
    return dest


def main(argv: list[str]) -> int:
    names = argv or list(SCENARIOS)
    for n in names:
        if n not in SCENARIOS:
            raise SystemExit(f"unknown recording {n!r}; known: {', '.join(SCENARIOS)}")
        record(n)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
