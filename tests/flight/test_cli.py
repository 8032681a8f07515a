"""offboard sim / compare / bench sim from the command line."""
import re
import json
import subprocess
import sys

import numpy as np
import pytest

from offboard.cli import main
from tests.conftest import CONFIGS, REPO


def test_sim_writes_the_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    mj = tmp_path / "m" / "metrics.json"
    rc = main(["sim", "--config", str(CONFIGS / "flight.yaml"), "--set", "scenario.duration_s=4",
               "--out", str(out), "--metrics-json", str(mj)])
    assert rc == 0
    names = {p.name for p in out.iterdir()}
    assert {"trace.npz", "metrics.json", "config.yaml"} <= names
    # the paper's figures: weight norms of both loops (2-3), position (4), attitude (5), 3-D (6),
    # and the tracking errors over time (7)
    pngs = sorted(n for n in names if n.endswith(".png"))
    assert [n[:4] for n in pngs] == ["fig2", "fig3", "fig4", "fig5", "fig6", "fig7"], pngs
    from PIL import Image
    with Image.open(out / "fig7_tracking_error.png") as im:
        assert im.info["Description"] == "series: simulation (ground truth); t: 0.000 .. 4.000 s"
    m = json.loads(mj.read_text())
    assert m["sim_s"] == 4.0 and not m["diverged"]
    assert m["verdict"] == "ok" and m["tracking_bound_m"] == 0.10
    tr = np.load(out / "trace.npz")
    assert tr["state"].shape[1] == 12
    # the recorded effective config reloads to the same run
    from offboard.config import load_config
    assert load_config(out / "config.yaml").scenario.duration_s == 4.0
    assert "real time" in capsys.readouterr().out


def test_sim_without_plots_and_a_diverging_controller_exits_zero(tmp_path):
    rc = main(["sim", "--config", str(CONFIGS / "paper.yaml"), "--controller", "mb-tsmc",
               "--no-plots", "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["diverged"] is True and m["verdict"] == "diverged"
    assert not list(tmp_path.glob("*.png"))


def test_bad_override_exits_2_naming_the_key():
    r = subprocess.run([sys.executable, "-m", "offboard", "sim", "--config",
                        str(CONFIGS / "flight.yaml"), "--set", "position_controller.eps=-1"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "position_controller.eps" in r.stderr and "> 0" in r.stderr


def test_compare_prints_one_table(tmp_path, capsys):
    rc = main(["compare", "--config", str(CONFIGS / "flight.yaml"), "--set", "scenario.duration_s=4",
               "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    for c in ("ann-tsmc", "mb-tsmc", "linear-smc", "px4-cascade"):
        assert c in out
    data = json.loads((tmp_path / "compare.json").read_text())
    assert {"ann-tsmc", "px4-cascade"} <= set(data)
    assert (tmp_path / "compare.md").read_text().count("|") > 10


def test_bench_sim_prints_figures(capsys):
    rc = main(["bench", "sim", "--repeat", "1", "--configs", str(CONFIGS / "flight.yaml")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "real-time factor" in out and "per call: plant RK4" in out and "position law" in out
    assert re.search(r"host reference: 2M-iteration Python loop \d+\.\d+ s", out)
    from offboard.control.compile import numba_available
    assert ("jit    wall_s over 1 runs" in out) == numba_available()
    assert ("jit: not run: numba is not installed" in out) == (not numba_available())


SHORT = ["scenario.duration_s=3", "scenario.metrics_start_s=1.0"]


def test_sim_backend_choice_and_refusals(capsys):
    from offboard.config import load_config
    from offboard.control.compile import numba_available
    from offline_sim.sim import simulate
    cfg = load_config(CONFIGS / "flight.yaml", SHORT)
    # the other controllers exist in the python loop only: auto falls back, jit refuses
    res, backend, load_s = simulate(cfg, "px4-cascade", "auto")
    assert backend == "python" and load_s == 0.0 and not res.metrics["diverged"]
    with pytest.raises(ValueError, match="ann-tsmc only"):
        simulate(cfg, "px4-cascade", "jit")
    with pytest.raises(ValueError, match="backend must be one of"):
        simulate(cfg, "ann-tsmc", "fortran")
    py, backend, _ = simulate(cfg, "ann-tsmc", "python")
    assert backend == "python"
    _, backend, _ = simulate(cfg, "ann-tsmc", "auto")
    assert backend == ("jit" if numba_available() else "python")
    rc = main(["sim", "--config", str(CONFIGS / "flight.yaml"), "--set", "scenario.duration_s=3",
               "--backend", "python"])
    assert rc == 0 and "backend python)" in capsys.readouterr().out


@pytest.mark.skipif(not __import__("offboard.control.compile").control.compile.numba_available(),
                    reason="the compiled loop needs the extra 'fast' (numba)")
def test_compiled_sim_is_the_python_loop(capsys):
    from offboard.config import load_config
    from offline_sim.sim import run, run_compiled
    cfg = load_config(CONFIGS / "flight.yaml", SHORT + ["sim.link_delay_s=0.005"])
    py = run(cfg)
    jit, load_s = run_compiled(cfg)
    assert load_s >= 0.0 and jit.metrics["wall_s"] > 0.0
    assert set(jit.trace) == set(py.trace)
    for key, a in py.trace.items():
        np.testing.assert_allclose(jit.trace[key], a, rtol=0, atol=1e-9, err_msg=key)
    for key in ("pos_rms_3d_m", "pos_max_3d_m", "tilt_max_rad", "thrust_tv_n_s"):
        assert jit.metrics[key] == pytest.approx(py.metrics[key], rel=1e-9, abs=1e-12), key
    rc = main(["sim", "--config", str(CONFIGS / "flight.yaml"), "--set", "scenario.duration_s=3",
               "--backend", "jit"])
    assert rc == 0 and "backend jit, compiled loop loaded in" in capsys.readouterr().out


def _commands():
    from offboard.cli import discover
    cmds = [[c] for c in discover("offboard.commands")]
    cmds += [["bench", b] for b in discover("offboard.benchmarks")]
    return cmds


def test_every_command_has_working_help():
    """argparse %-formats help strings: a stray '%' in one breaks --help of all."""
    import contextlib
    import io
    for argv in [[]] + _commands():
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            try:
                main(argv + ["--help"])
            except SystemExit as e:
                assert e.code == 0, argv
        assert "usage:" in buf.getvalue(), argv


def test_every_commands_name_is_its_module_name_with_dashes():
    """cli.build_parser finds a named command's module without importing the others."""
    from offboard.cli import command_names, discover
    for package in ("offboard.commands", "offboard.benchmarks"):
        for name, mod in discover(package).items():
            assert name == mod.__name__.rpartition(".")[2].replace("_", "-")
    assert sorted(discover("offboard.commands")) == sorted(command_names("offboard.commands"))


def test_offboard_run_starts_without_importing_the_other_commands():
    code = ("import sys\nfrom offboard import cli\ncli.build_parser(['run', '--no-plots'])\n"
            "print(sorted(m for m in sys.modules if m.startswith(('offboard.commands.', "
            "'offboard.benchmarks', 'offline_sim', 'plant_sitl', 'matplotlib'))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['offboard.commands.run']"
    # the others are still valid choices, and the list names them all
    r = subprocess.run([sys.executable, "-m", "offboard", "nosuch"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "'tune'" in r.stderr and "'setup-signing'" in r.stderr
