"""A SITL killed with SIGKILL leaves truth.npz.parts/ and no truth.npz; `plant-sitl
recover-truth DIR` assembles truth.npz from the parts (bounded in time, loopback only)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from offboard.commands.demo import Sitl
from offboard.config import default_config_path
from plant_sitl import truth as truth_mod
from plant_sitl.truth import CHUNK_SAMPLES, FIELDS, TruthRecorder, _sample_bytes
from tests.daemon.test_sitl_integration import ports4


def recover_cli(d: Path):
    return subprocess.run([sys.executable, "-m", "plant_sitl", "recover-truth", str(d)],
                          capture_output=True, text=True, timeout=60)


def test_sigkilled_sitl_truth_is_recovered_by_the_documented_command(tmp_path):
    a, b, c, d = ports4()
    cmd = [sys.executable, "-m", "plant_sitl", "--config", str(default_config_path("flight.yaml")),
           "--set", f"sitl.offboard_local_port={a}", "--set", f"sitl.offboard_remote_port={b}",
           "--set", f"sitl.gcs_local_port={c}", "--set", f"sitl.gcs_remote_port={d}",
           "--speed", "20", "--log-dir", str(tmp_path)]
    sitl = Sitl(cmd, tmp_path / "sitl.log")
    sitl.start()
    parts = tmp_path / "truth.npz.parts"
    want = 3 * CHUNK_SAMPLES
    try:
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end:
            # every field's part file (a chunk is written field by field: the kill may fall
            # between two of them, and recovery keeps the chunks all fields hold)
            if all((parts / name).exists()
                   and (parts / name).stat().st_size >= want * _sample_bytes(tc, k)
                   for name, tc, _, k in FIELDS):
                break
            time.sleep(0.05)
        else:
            pytest.fail("the SITL wrote no three chunks of truth within 30 s")
        os.kill(sitl.proc.pid, signal.SIGKILL)
        sitl.proc.wait(10)
    finally:
        if sitl.proc.poll() is None:
            sitl.proc.kill()
        sitl.stop()
    assert sitl.proc.returncode == -signal.SIGKILL
    assert not (tmp_path / "truth.npz").exists() and parts.is_dir()
    r = recover_cli(tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "samples)" in r.stdout
    assert not parts.exists()
    with np.load(tmp_path / "truth.npz") as z:
        assert sorted(z.files) == sorted(name for name, *_ in FIELDS)
        got = {k: z[k] for k in z.files}
    n = len(got["t_s"])
    assert n >= want and n % CHUNK_SAMPLES == 0
    for name, _, dt, k in FIELDS:
        assert got[name].dtype == dt and got[name].shape == ((n, k) if k > 1 else (n,)), name
    # the position stream's samples in order, at its default rate (no daemon asked for
    # another: PX4's onboard 30 Hz), on the ground and disarmed
    dt = np.diff(got["t_s"])
    assert np.all(dt > 0.0) and np.median(dt) == pytest.approx(1 / 30, abs=2e-3)
    assert np.all(np.diff(got["time_boot_ms"]) > 0)
    assert not got["armed"].any()
    np.testing.assert_allclose(np.linalg.norm(got["q_ned_frd"], axis=1), 1.0, atol=1e-9)
    # nothing left to recover: a clear error, exit 2
    r = recover_cli(tmp_path)
    assert r.returncode == 2 and "nothing to recover" in r.stderr


def test_recovery_drops_a_chunk_torn_by_the_kill(tmp_path):
    rec = TruthRecorder(tmp_path / "truth.npz", chunk=10)
    for i in range(25):
        rec.append(i * 0.01, i * 10, (i, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                   True, 6)
    # killed inside a flush: the first fields got their third chunk, the rest half a sample
    rec._pending = 0
    parts = tmp_path / "truth.npz.parts"
    with open(parts / "t_s", "ab") as f:
        f.write(np.arange(20, 30, dtype="<f8").tobytes())
    with open(parts / "pos_ned_m", "ab") as f:
        f.write(b"\0" * 12)
    assert truth_mod.whole_samples(parts) == 20
    assert truth_mod.recover(tmp_path) == 20
    with np.load(tmp_path / "truth.npz") as z:
        assert all(len(z[name]) == 20 for name, *_ in FIELDS)
        np.testing.assert_array_equal(z["time_boot_ms"], np.arange(20) * 10)
        np.testing.assert_array_equal(z["pos_ned_m"][:, 0], np.arange(20))
    assert not (tmp_path / "truth.npz.tmp").exists()
