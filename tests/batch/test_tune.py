"""offboard tune writes a configuration the loader accepts, with tune.json and the plot."""

from __future__ import annotations

import json

from offboard.cli import main
from offboard.config import default_config_path, load_config
from offline_sim.tune import baseline_vector, candidate_overrides, search_space


def test_tune_tiny_budget_writes_loadable_config(tmp_path):
    out = tmp_path / "t"
    rc = main(["tune", "--config", str(default_config_path("flight.yaml")), "--method", "ga",
               "--budget", "8", "--mc-n", "2", "--heldout-n", "2", "--pop", "3", "--seed", "4",
               "--workers", "1", "--quiet", "--out", str(out),
               "--set", "scenario.duration_s=1.5", "--set", "scenario.metrics_start_s=0.5"])
    assert rc == 0
    cfg = load_config(out / "best.yaml")
    assert cfg.scenario.duration_s == 1.5
    tj = json.loads((out / "tune.json").read_text())
    ov = tj["objective_values"]
    for k in ("baseline_search", "best_search", "baseline_heldout", "best_heldout"):
        assert ov[k] > 0
    assert ov["best_search"] <= ov["baseline_search"]
    assert tj["sims_search"] <= 8 and tj["history"][-1]["sims"] == tj["sims_search"]
    assert (out / "convergence.png").stat().st_size > 1000
    # the YAML's gains are the reported best overrides
    for o in tj["best_overrides"]:
        key, val = o.split("=", 1)
        node = cfg
        for part in key.split("."):
            node = getattr(node, part)
        assert str(list(node) if isinstance(node, tuple) else node).replace(" ", "") == val.replace(" ", "")


def test_search_space_respects_schema_bounds():
    cfg = load_config(default_config_path("flight.yaml"))
    dims = search_space(cfg, span=50.0)
    assert len(dims) == 20
    for d in dims:
        assert d.lo < d.hi
        if d.key.endswith("beta"):
            assert 0.0 < d.lo and d.hi < 1.0
    import numpy as np
    for u in (np.zeros(20), np.ones(20), baseline_vector(cfg, dims)):
        load_config(default_config_path("flight.yaml"), candidate_overrides(cfg, dims, u))
