"""offboard montecarlo --scheduler on a local Dask cluster gives the local results."""

from __future__ import annotations

import json

import pytest

distributed = pytest.importorskip("dask.distributed")   # .ci/run installs the dask extra

from offboard.cli import main
from offboard.config import default_config_path

ARGS = ["--n", "3", "--seed", "2", "--no-plots", "--set", "scenario.duration_s=1.5",
        "--set", "scenario.metrics_start_s=0.5"]


def test_montecarlo_on_local_dask_cluster(tmp_path):
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                       host="127.0.0.1", protocol="tcp", dashboard_address=None)
    try:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        cfg = str(default_config_path("flight.yaml"))
        assert main(["montecarlo", "--config", cfg, "--scheduler", addr, "--out", str(tmp_path / "d")] + ARGS) == 0
    finally:
        cluster.close()
    assert main(["montecarlo", "--config", cfg, "--workers", "1", "--out", str(tmp_path / "l")] + ARGS) == 0
    d = json.loads((tmp_path / "d" / "summary.json").read_text())
    loc = json.loads((tmp_path / "l" / "summary.json").read_text())
    assert d["workers"] == "dask"
    assert [m["pos_rms_3d_m"] for m in d["members"]] == [m["pos_rms_3d_m"] for m in loc["members"]]


def test_scheduler_needs_dask_message(monkeypatch):
    import builtins
    real = builtins.__import__

    def fake(name, *a, **k):
        if name.startswith("dask"):
            raise ImportError(name)
        return real(name, *a, **k)
    monkeypatch.setattr(builtins, "__import__", fake)
    from offboard.commands.montecarlo import connect_scheduler
    with pytest.raises(SystemExit, match=r"\[dask\]"):
        connect_scheduler("tcp://127.0.0.1:1")
