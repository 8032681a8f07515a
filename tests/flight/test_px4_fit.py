"""Fidelity of the simulated PX4 inner loop against a genuine PX4 SIH (issue 14, item 3): the
recorded SET_ATTITUDE_TARGET stream of the identification flight (extract
tests/data/px4_sih_sysid_streams.npz, SOURCES.md) replayed into offboard/control/px4_inner.py
driving the plant, compared with PX4's recorded ATTITUDE."""

import pytest

from offboard.benchmarks.px4_fit import (BAR_AMP_REL, BAR_OVERSHOOT_PP, BAR_RISE_REL,
                                         BAR_RMS_RAD, BUNDLED, fit, load, read_params_file)


@pytest.fixture(scope="module")
def data():
    return load(BUNDLED)


@pytest.fixture(scope="module")
def result(data):
    return fit(data)


def test_every_phase_is_replayed(result):
    # GIVEN the extract WHEN fitted THEN the four excited phases are there, with the issue's
    # 0.2 rad steps (4 per axis) and 5 chirp windows per axis
    ph = result["phases"]
    assert set(ph) == {"roll_steps", "pitch_steps", "roll_chirp", "pitch_chirp"}
    assert len(ph["roll_steps"]["steps"]) == 4 and len(ph["pitch_steps"]["steps"]) == 4
    assert len(ph["roll_chirp"]["windows"]) == 5 and len(ph["pitch_chirp"]["windows"]) == 5


def test_attitude_rms_difference_within_0_03_rad(result):
    for name, row in result["phases"].items():
        assert row["rms_rad"] <= BAR_RMS_RAD, name


def test_step_rise_time_within_20_percent_and_overshoot_within_5_points(result):
    for name in ("roll_steps", "pitch_steps"):
        for s in result["phases"][name]["steps"]:
            a, b = s["px4"]["rise"], s["sim"]["rise"]
            assert a is not None and b is not None, (name, s["t_step"])
            assert abs(b / a - 1.0) <= BAR_RISE_REL, (name, s["t_step"], a, b)
            assert abs(s["sim"]["overshoot_pct"] - s["px4"]["overshoot_pct"]) <= BAR_OVERSHOOT_PP


def test_chirp_amplitude_ratio_within_20_percent_per_window(result):
    for name in ("roll_chirp", "pitch_chirp"):
        for w in result["phases"][name]["windows"]:
            assert abs(w["amp_sim"] / w["amp_px4"] - 1.0) <= BAR_AMP_REL, (name, w["f_hz"])
    assert result["all_ok"]


def test_the_bars_reject_a_loop_that_is_not_px4s(data):
    # GIVEN the project's former PX4-cascade attitude gain (MC_ROLL_P = MC_PITCH_P = 6.5) or no
    # motor lag WHEN fitted THEN the bars are missed: the fit tells such loops apart
    assert not fit(data, {"MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5})["all_ok"]
    assert not fit(data, {"SIH_T_TAU": 0.0})["all_ok"]


def test_parameter_files_are_read(tmp_path):
    # GIVEN a CSV as read back over MAVLink and a QGC .params file THEN both give name -> value
    (tmp_path / "a.csv").write_text("name,value,mav_param_type\nMC_ROLL_P,5.5,9\n")
    (tmp_path / "b.params").write_text("# QGC\n1\t1\tMC_ROLL_P\t5.5\t9\n")
    assert read_params_file(tmp_path / "a.csv") == {"MC_ROLL_P": 5.5}
    assert read_params_file(tmp_path / "b.params") == {"MC_ROLL_P": 5.5}
    (tmp_path / "c.txt").write_text("nothing here\n")
    with pytest.raises(ValueError, match="no parameters"):
        read_params_file(tmp_path / "c.txt")


def test_the_command_prints_the_figures_and_a_figure(tmp_path, capsys):
    # GIVEN the bundled extract and SIH's parameter set WHEN `offboard fit-inner-loop` runs
    from offboard.cli import main
    params = tmp_path / "p.csv"
    params.write_text("name,value,mav_param_type\nMC_ROLL_P,4,9\nMC_PITCH_P,4,9\n")
    png = tmp_path / "fit.png"
    rc = main(["fit-inner-loop", "--tlog", str(BUNDLED), "--params", str(params), "--plot", str(png)])
    out = capsys.readouterr().out
    # THEN it exits 0 (every bar met), prints each phase's RMS and writes the figure
    assert rc == 0 and "all bars met" in out
    assert out.count("RMS(sim - PX4 ATTITUDE)") == 4 and png.stat().st_size > 10000


def test_a_tlog_without_an_identification_flight_is_refused_clearly(capsys):
    # GIVEN a real PX4 tlog with no SET_ATTITUDE_TARGET stream nor phase marks
    from offboard.cli import main
    from tests.conftest import REPO
    rc = main(["fit-inner-loop", "--tlog",
               str(REPO / "tests/data/px4_quad_real_manual_offboard-rejected_2020-06-12.tlog")])
    # THEN exit 2 with what is missing, no traceback
    assert rc == 2
    assert "needs ATTITUDE, SET_ATTITUDE_TARGET and NAMED_VALUE_INT 'phase'" in capsys.readouterr().err
