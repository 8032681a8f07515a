"""Shared test helpers. Everything here is loopback-only and bounded in time."""
from __future__ import annotations

import functools
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
DATA = REPO / "tests" / "data"


@functools.lru_cache(maxsize=None)
def sim_metrics(config: str, overrides: tuple[str, ...] = (), controller: str = "ann-tsmc"):
    """Run the in-process closed loop once per (config, overrides, controller) per session."""
    from offboard.config import load_config
    from offline_sim.sim import run
    cfg = load_config(CONFIGS / config, overrides)
    return run(cfg, controller)


@pytest.fixture
def repo() -> Path:
    return REPO
