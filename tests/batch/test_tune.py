"""offboard tune writes a configuration the loader accepts, with tune.json and the plot."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from offboard.cli import main
from offboard.config import config_from_dict, default_config_path, load_config
from offboard.control.compile import numba_available
from offline_sim.montecarlo import draw_overrides, read_raw
from offline_sim.tune import baseline_vector, candidate_overrides, evaluate, search, search_space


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
    # (best <= baseline on the search batch holds by construction: the baseline is in the first
    # generation; that the search finds minima is tested below against known ones)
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
    for u in (np.zeros(20), np.ones(20), baseline_vector(cfg, dims)):
        load_config(default_config_path("flight.yaml"), candidate_overrides(cfg, dims, u))


# ------------------------------------------------------------ the search against known optima

_USTAR = np.array([0.2, 0.75, 0.5, 0.03, 0.97, 0.35])   # two coordinates next to the walls


@pytest.mark.parametrize("method", ["pso", "ga"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_search_finds_the_minimum_of_a_bowl(method, seed):
    """The tuner's own search (PSO and GA, as `offboard tune` runs them) on f(u) = |u - u*|^2,
    whose minimum u* is known; 400 candidates, a population of 12, as a 6400-sim tune would."""
    calls = []

    def f(U):
        calls.append(len(U))
        return np.sum((U - _USTAR) ** 2, axis=1)
    x0 = np.full(6, 0.5)
    u, fu, f0 = search(f, x0, 400, 12, method, np.random.default_rng(seed))
    assert f0 == pytest.approx(float(np.sum((x0 - _USTAR) ** 2)))     # the baseline came first
    assert sum(calls) == 400 and max(calls) <= 12
    assert np.max(np.abs(u - _USTAR)) < 0.05, (method, seed, u)
    assert fu == pytest.approx(float(np.sum((u - _USTAR) ** 2))) and fu < 2.5e-3


@pytest.mark.parametrize("method", ["pso", "ga"])
def test_search_recovers_known_gains_through_the_search_space(method):
    """Through the real search space and --set strings: the objective is the log-distance of a
    candidate's gains from a known configuration's (flight-tuned.yaml's, inside flight.yaml's
    search space), so its minimum, in gain space, is known; the search must land within 10 %
    of every searched gain."""
    cfg = load_config(default_config_path("flight.yaml"))
    target = load_config(default_config_path("flight-tuned.yaml"))
    dims = search_space(cfg)
    want = baseline_vector(target, dims)
    assert np.all((want > 0.0) & (want < 1.0))       # the target is inside the space

    def gains(c, d):
        node = c
        for part in d.key.split("."):
            node = getattr(node, part)
        return node[d.axes[0]] if d.axes is not None else node

    raw = read_raw(default_config_path("flight.yaml"))

    def f(U):
        out = []
        for u in U:
            c = config_from_dict(raw, candidate_overrides(cfg, dims, u))
            out.append(sum(math.log(gains(c, d) / gains(target, d)) ** 2 for d in dims))
        return np.array(out)
    u, fu, f0 = search(f, baseline_vector(cfg, dims), 1000, 12, method, np.random.default_rng(0))
    best = load_config(default_config_path("flight.yaml"), candidate_overrides(cfg, dims, u))
    worst = max(abs(gains(best, d) / gains(target, d) - 1.0) for d in dims)
    assert worst < 0.10, (method, worst, candidate_overrides(cfg, dims, u))
    assert fu < 0.01 * f0


def test_shipped_tuned_config_beats_the_default_on_the_monte_carlo_set():
    """configs/flight-tuned.yaml against configs/flight.yaml on the same Monte Carlo members
    (the held-out set its header names: flight.yaml's ranges, its seed), scored with the
    tuner's acceptance objective ('worst': max pos RMS + 0.001 x max roll/pitch torque TV).
    With numba, the header's 64 members (about 4 s), and the header's figures must come
    back; without it, the first 12 draws of that seed (the numpy batch is ~8x slower)."""
    tuned = default_config_path("flight-tuned.yaml")
    header = re.search(r"held-out batch \((\d+) members, seed (\d+)\): baseline ([\d.e-]+), best ([\d.e-]+)",
                       tuned.read_text())
    assert header, "flight-tuned.yaml's header names its held-out batch"
    n, seed = int(header[1]), int(header[2])
    full = numba_available()
    default = default_config_path("flight.yaml")
    members = draw_overrides(load_config(default), n if full else 12, seed)
    scores = {}
    for path in (default, tuned):
        (f, ms), = evaluate(read_raw(path), [], [[]], members, "worst", 0.001, workers=1)
        assert not any(m["diverged"] for m in ms), path.name
        scores[path.name] = f
    print(f"{len(members)} members, seed {seed}: {scores}")
    assert scores["flight-tuned.yaml"] < 0.6 * scores["flight.yaml"], scores
    if full:
        assert scores["flight.yaml"] == pytest.approx(float(header[3]), rel=1e-5), scores
        assert scores["flight-tuned.yaml"] == pytest.approx(float(header[4]), rel=1e-5), scores
