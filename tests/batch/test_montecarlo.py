"""offboard montecarlo: summary schema, randomised members, reproducible worst cases."""

from __future__ import annotations

import json
import shlex

import pytest

from offboard.cli import main
from offboard.config import default_config_path, load_config
from offline_sim.sim import run

FLIGHT = str(default_config_path("flight.yaml"))
SHORT = ["--set", "scenario.duration_s=2", "--set", "scenario.metrics_start_s=1.0"]


@pytest.fixture(scope="module")
def mc(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc")
    rc = main(["montecarlo", "--config", FLIGHT, "--n", "6", "--seed", "5", "--workers", "2",
               "--out", str(out)] + SHORT + [
        "--set", "montecarlo.gust_std_m_s2=[0.0, 0.3]",
        "--set", "montecarlo.initial_pos_offset_m=0.1",
        "--set", "montecarlo.initial_euler_offset_rad=0.05",
        "--set", "montecarlo.drag_scale=[0.5, 2.0]"])
    assert rc == 0
    return out, json.loads((out / "summary.json").read_text())


def test_summary_schema(mc):
    out, s = mc
    for key in ("throughput_vehicle_s_per_s", "success_rate", "success_bound_pos_rms_m", "stats",
                "worst_pos_rms", "worst_torque_tv", "worst_tilt", "members", "n", "seed", "ranges",
                "diverged", "wall_s", "sim_s_total"):
        assert key in s, key
    assert s["n"] == 6 and len(s["members"]) == 6
    assert s["throughput_vehicle_s_per_s"] > 0
    assert 0.0 <= s["success_rate"] <= 1.0
    assert s["success_rate"] == sum(m["success"] for m in s["members"]) / 6
    for key in ("pos_rms_3d_m", "tilt_max_rad", "torque_tv_roll_pitch_nm_s"):
        st = s["stats"][key]
        assert st["count"] == 6 and st["min"] <= st["median"] <= st["max"]
    assert (out / "histograms.png").stat().st_size > 1000
    # every randomised quantity differs between members
    keys = {o.split("=")[0] for m in s["members"] for o in m["overrides"]}
    assert {"plant.mass_scale", "plant.inertia_scale", "plant.drag_scale", "scenario.disturbance.scale",
            "sim.link_delay_s", "scenario.disturbance.gusts.seed", "scenario.initial.pos_m",
            "scenario.initial.euler_rad"} <= keys
    assert len({tuple(m["overrides"]) for m in s["members"]}) == 6


def test_worst_case_reproduces_with_offboard_sim(mc, tmp_path):
    _, s = mc
    worst = s["worst_pos_rms"][0]
    argv = shlex.split(worst["command"])
    assert argv[:2] == ["offboard", "sim"]
    mj = tmp_path / "m.json"
    assert main(argv[1:] + ["--metrics-json", str(mj), "--no-plots"]) == 0
    m = json.loads(mj.read_text())
    assert m["pos_rms_3d_m"] == pytest.approx(worst["pos_rms_3d_m"], rel=1e-9, abs=0)
    assert m["diverged"] == worst["diverged"]


def test_same_seed_same_members_and_bad_input_refused(tmp_path, capsys):
    from offline_sim.montecarlo import draw_overrides
    cfg = load_config(FLIGHT)
    assert draw_overrides(cfg, 5, 9) == draw_overrides(cfg, 5, 9)
    assert draw_overrides(cfg, 5, 9) != draw_overrides(cfg, 5, 10)
    assert main(["montecarlo", "--config", FLIGHT, "--n", "2", "--set", "montecarlo.mass_scale=[1.5, 1.2]"]) == 2
    assert "montecarlo.mass_scale" in capsys.readouterr().err
