"""Issue 15, item 6: why mb-tsmc diverges on configs/paper.yaml, and the non-singular terminal
sliding mode baseline ``ntsm`` (Feng, Yu, Man, Automatica 38 (2002) 2159-2167).

The finding (docs/findings.md): the terminal surface's singular rate term
alpha beta |e|^(beta-1) e_dot is NOT what makes mb-tsmc diverge there; the attitude loop's
feed-forward of the command filter's xi_d_ddot, the second derivative of an attitude command
that chatters with the position loop's sign(), is."""

from __future__ import annotations

import dataclasses
import math

import pytest

from offboard.config import default_config_path, load_config
from offboard.control import (AttitudeThrustCmd, RefSample, attitude_to_thrust_vector,
                              build_attitude_law, build_position_law)
from offboard.control.ntsm import ntsm_rate_term, ntsm_surface, sig_pow
from offboard.control.tsm import surface, surface_rate_term
from offline_sim.sim import run

PAPER = default_config_path("paper.yaml")
NO_FF = "baselines.attitude_reference_accel_feedforward=false"


# ------------------------------------------------------------------ the two surfaces, 1 axis

def test_ntsm_surface_and_rate_term_are_feng_yu_man():
    b, pq = 1.7, 5.0 / 3.0
    assert sig_pow(-8.0, 1.0 / 3.0) == pytest.approx(-2.0) and sig_pow(0.0, 0.5) == 0.0
    assert ntsm_surface(0.3, -0.8, b, pq) == pytest.approx(0.3 - 0.8 ** pq / b)
    # on s = e + (1/b) sig(e_dot)^(p/q), the rate term cancels s's e_dot: with
    # e_ddot = -rate term, s_dot = e_dot + (p/q)/b |e_dot|^(p/q-1) e_ddot = 0
    for e_dot in (-2.0, -0.1, 0.05, 1.5):
        s_dot = e_dot + pq / b * abs(e_dot) ** (pq - 1.0) * -ntsm_rate_term(e_dot, b, pq)
        assert s_dot == pytest.approx(0.0, abs=1e-12)


def test_both_loops_of_ntsm_use_the_non_singular_surface_and_its_rate_term():
    """The position law's thrust vector and the attitude law's torque are the model-based
    law with s and the rate term of ntsm.py (paper.yaml: no limits, sign())."""
    cfg = load_config(PAPER)
    b, pq = cfg.baselines.ntsm_beta_position, cfg.baselines.ntsm_p_over_q
    pos = build_position_law("ntsm", cfg.position_controller, cfg.vehicle, cfg.baselines)
    p, v = (0.3, -0.2, 2.1), (-0.2, 0.4, 0.1)
    ref = RefSample((0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (0.1, 0.0, 0.0), 0.0, 0.0)
    cmd, _, diag = pos.step(pos.initial_state(), (p, v, 0.0), ref, 1e-3)
    m, g, pc = cfg.vehicle.mass_kg, cfg.vehicle.gravity_m_s2, cfg.position_controller
    want = []
    for i in range(3):
        e, ed = p[i] - ref.pos_enu_m[i], v[i] - ref.vel_enu_m_s[i]
        s = ntsm_surface(e, ed, b[i], pq)
        assert diag.s[i] == pytest.approx(s, rel=1e-12)
        y = -cfg.vehicle.drag_lin_n_s_m[i] / m * v[i] - ref.acc_enu_m_s2[i] + ntsm_rate_term(ed, b[i], pq)
        want.append(-m * (y + pc.c1[i] * s + pc.c2[i] * math.copysign(1.0, s) - (g if i == 2 else 0.0)))
    got = attitude_to_thrust_vector(cmd.roll_rad, cmd.pitch_rad, cmd.yaw_rad, cmd.thrust_n)
    assert got == pytest.approx(tuple(want), rel=1e-9)
    ba = cfg.baselines.ntsm_beta_attitude
    att = build_attitude_law("ntsm", cfg.attitude_controller, cfg.plant, cfg.baselines)
    xi, xid = (0.05, -0.02, 0.01), (0.3, -0.1, 0.0)
    tau, _, adiag = att.step(att.initial_state(), (xi, xid), AttitudeThrustCmd(0.0, 0.0, 0.0, 7.26, 0.0), 1e-3)
    for i in range(3):
        assert adiag.s[i] == pytest.approx(ntsm_surface(xi[i], xid[i], ba[i], pq), rel=1e-12)


def _double_integrator(law, e0, ed0, c1=15.0, c2=0.5, dt=1e-3, n=3000):
    """e_ddot = u on one axis with u = -(rate term + c1 s + c2 sign(s)); returns max |u|, final e."""
    e, ed, umax = e0, ed0, 0.0
    for _ in range(n):
        s, r = law(e, ed)
        u = -(r + c1 * s + c2 * (1.0 if s > 0 else (-1.0 if s < 0 else 0.0)))
        umax = max(umax, abs(u))
        ed += u * dt
        e += ed * dt
    return umax, e


def test_singular_rate_term_blows_the_command_up_as_e_goes_to_zero_and_ntsm_does_not():
    """The classic TSM singularity, minimal case: a double integrator crossing e = 0 with
    e_dot = 1. The TSM command grows as e_min^(beta-1) (only the guard bounds it); the NTSM
    command does not depend on e at all near 0 and stays bounded."""
    alpha, beta = 1.1, 0.5
    tsm = {}
    for e_min in (1e-3, 1e-5, 1e-7):
        tsm[e_min] = _double_integrator(
            lambda e, ed: (surface(e, ed, alpha, beta), surface_rate_term(e, ed, alpha, beta, e_min)),
            0.0, 1.0)[0]
    # x sqrt(100) per decade pair of the guard: the command is the guard's, not the plant's
    assert tsm[1e-5] > 5.0 * tsm[1e-3] and tsm[1e-7] > 5.0 * tsm[1e-5], tsm
    assert tsm[1e-7] > 1e3
    b, pq = 1.7, 5.0 / 3.0
    umax, e_end = _double_integrator(lambda e, ed: (ntsm_surface(e, ed, b, pq), ntsm_rate_term(ed, b, pq)),
                                     0.0, 1.0)
    # |u| <= (b q/p) |e_dot|^(1/3) + c1 |s| + c2 at the start, and it converges
    assert umax <= b / pq * 1.0 + 15.0 / b + 0.5 + 1e-9, umax
    assert abs(e_end) < 1e-2


# ------------------------------------------------------------------ the real cause, 1 axis

@pytest.mark.parametrize("controller", ["mb-tsmc", "ntsm", "linear-smc"])
def test_chattering_command_becomes_torque_through_the_reference_accel_feedforward(controller):
    """The attitude law at rest, fed a roll command that flips +-5 mrad every 1 ms step (what
    a sign()-switching position loop sends): the 200 rad/s command filter's xi_d_ddot, fed
    forward, turns it into about 1 N m of roll torque (J = 0.004 kg m^2, paper.yaml has no
    torque limit); without the feed-forward the torque is ~ 20x smaller, as for ann-tsmc.
    The guard e_min (1e-3 or 1, i.e. the singular growth of the rate term removed for
    |e| < 1) changes nothing."""
    cfg = load_config(PAPER)

    def max_torque(ff, e_min, ctrl=controller):
        law = build_attitude_law(ctrl, dataclasses.replace(cfg.attitude_controller, e_min=e_min), cfg.plant,
                                 dataclasses.replace(cfg.baselines, attitude_reference_accel_feedforward=ff))
        st, mx = law.initial_state(), 0.0
        for k in range(200):
            cmd = AttitudeThrustCmd(0.005 if k % 2 else -0.005, 0.0, 0.0, 7.26, 0.0)
            tau, st, _ = law.step(st, ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), cmd, 1e-3)
            mx = max(mx, abs(tau[0]))
        return mx
    with_ff = {em: max_torque(True, em) for em in (1e-3, 1.0)}
    without = {em: max_torque(False, em) for em in (1e-3, 1.0)}
    ann = max_torque(True, 1e-3, "ann-tsmc")
    assert min(with_ff.values()) > 0.8, with_ff
    assert max(without.values()) < 0.1 * min(with_ff.values()), (with_ff, without)
    assert ann < 0.1 * min(with_ff.values())
    assert with_ff[1.0] == pytest.approx(with_ff[1e-3], rel=0.05)


# ------------------------------------------------------------------ the paper's scenario

def _fly(controller, overrides=()):
    return run(load_config(PAPER, list(overrides)), controller).metrics


def test_mb_tsmc_diverges_on_paper_yaml_from_the_feedforward_not_the_singular_term():
    m = _fly("mb-tsmc")
    assert m["diverged"] and m["sim_s"] < 2.0, m["sim_s"]           # as issue 15 saw: 1.47 s
    # the rate term's growth removed for |e| < 1 (e_min = 1, its largest value): still diverges
    g = _fly("mb-tsmc", ["position_controller.e_min=1.0", "attitude_controller.e_min=1.0"])
    assert g["diverged"] and g["sim_s"] < 2.0, g["sim_s"]
    # the attitude reference acceleration not fed forward: it tracks the 20 s scenario
    f = _fly("mb-tsmc", [NO_FF])
    assert not f["diverged"] and f["pos_rms_3d_m"] < 0.02, f["pos_rms_3d_m"]


def test_ntsm_flies_paper_yaml_without_the_feedforward():
    """The non-singular baseline on the paper's scenario, gains and sign() switching (the
    surface replaced, beta = 1.7, p/q = 5/3): it tracks when the filtered reference
    acceleration is not fed forward, and, like mb-tsmc, diverges when it is."""
    m = _fly("ntsm", [NO_FF])
    assert not m["diverged"] and m["sim_s"] == pytest.approx(20.0), m["sim_s"]
    assert m["pos_rms_3d_m"] < 0.02 and m["pos_max_3d_m"] < 0.1, (m["pos_rms_3d_m"], m["pos_max_3d_m"])
    assert all(math.isfinite(v) for v in m["torque_tv_nm_s"])
    assert _fly("ntsm")["diverged"]


def test_compare_offers_ntsm(capsys):
    from offboard.cli import main
    rc = main(["compare", "--config", str(PAPER), "--controllers", "ntsm,mb-tsmc", "--set", NO_FF,
               "--set", "scenario.duration_s=4"])
    out = capsys.readouterr().out
    assert rc == 0
    rows = {line.split("|")[1].strip(): line for line in out.splitlines() if line.startswith("| ")}
    assert "ntsm" in rows and "mb-tsmc" in rows
    assert rows["ntsm"].split("|")[-3].strip() == "no"         # diverged column


# ------------------------------------------------------------------ scripts/finding_mb_tsmc.py

def _finding_script():
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[2] / "scripts" / "finding_mb_tsmc.py"
    spec = importlib.util.spec_from_file_location("finding_mb_tsmc", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_finding_script_cases_change_the_term_they_name_on_one_step():
    """The finding's table (docs/findings.md, finding 1) is made by wrapping the laws' module
    globals (surface_rate_terms, tsmc_core) per case. On one step of each mb-tsmc loop, off
    the hover, each case changes the command by exactly its term, in its loop only, and the
    globals are restored afterwards: if the laws stop calling through these globals, this fails
    instead of the script printing unpatched figures."""
    import offboard.control.attitude as att_mod
    import offboard.control.position as pos_mod
    fs = _finding_script()
    originals = (pos_mod.surface_rate_terms, pos_mod.tsmc_core, att_mod.tsmc_core)
    ref = RefSample((0.3, -0.2, 1.0), (0.5, 0.4, -0.3), (1.5, -2.0, 0.7), 0.1, 0.0)
    pmeas = ((0.1, 0.05, 0.8), (0.2, -0.1, 0.1), 0.1)
    p_rate = 0.7                        # roll rate only: f_xi = -k_ang p |p| / J on roll alone
    ameas = ((0.05, -0.04, 0.1), (p_rate, 0.0, 0.0))    # yaw at its command, at rest
    cmd = AttitudeThrustCmd(0.02, -0.03, 0.1, 7.26, 0.0)

    def step(case, record=None):
        rate_off, model, overrides = fs.CASES[case]
        cfg = load_config(PAPER, list(overrides))
        # built inside the block, as the script's run() builds them: a law wrapper takes the
        # laws as the modules hold them when it is made (the attitude law's expanded code)
        with fs.patched(rate_off, model, record) as calls:
            pl = build_position_law("mb-tsmc", cfg.position_controller, cfg.vehicle, cfg.baselines)
            al = build_attitude_law("mb-tsmc", cfg.attitude_controller, cfg.plant, cfg.baselines)
            # a primed command filter away from the roll and pitch commands: xi_d_ddot != 0
            ast = al.initial_state()._replace(filt=(0.0, 0.1, 0.0, -0.2, 0.1, 0.0), primed=True)
            c, _, _ = pl.step(pl.initial_state(), pmeas, ref, 1e-3)
            tau, _, _ = al.step(ast, ameas, cmd, 1e-3)
        assert calls == {"position": 1, "attitude": 1}
        u = attitude_to_thrust_vector(c.roll_rad, c.pitch_rad, c.yaw_rad, c.thrust_n)
        return u, tau, pl, al

    rec = []
    u0, t0, pl, al = step("everything (as the paper has it)", rec)
    assert (pos_mod.surface_rate_terms, pos_mod.tsmc_core, att_mod.tsmc_core) == originals
    plain = load_config(PAPER)                  # unwrapped: the same command, bit for bit
    plain_pl = build_position_law("mb-tsmc", plain.position_controller, plain.vehicle, plain.baselines)
    c, _, _ = plain_pl.step(plain_pl.initial_state(), pmeas, ref, 1e-3)
    assert attitude_to_thrust_vector(c.roll_rad, c.pitch_rad, c.yaw_rad, c.thrust_n) == u0
    (_, _, ka0, ka1, xdd0, xdd1), = rec
    assert min(abs(ka0), abs(ka1)) > 0.01 and min(abs(xdd0), abs(xdd1)) > 1.0, rec
    J, mass, pg = al.J, pl.mass, pl.gains
    k_pos = [surface_rate_term(pmeas[0][i] - ref[0][i], pmeas[1][i] - ref[1][i], pg.alpha[i], pg.beta[i],
                               pg.e_min) for i in range(3)]
    drag0 = al.gains.k_ang[0] * p_rate * abs(p_rate)
    assert min(map(abs, k_pos)) > 0.01 and abs(drag0) > 1e-6, (k_pos, drag0)

    def check(case, du=(0.0,) * 3, dt=(0.0,) * 3):
        u, t, _, _ = step(case)
        for i in range(3):
            assert u[i] - u0[i] == pytest.approx(du[i], rel=1e-6, abs=1e-9), (case, "u", i)
            assert t[i] - t0[i] == pytest.approx(dt[i], rel=1e-6, abs=1e-12), (case, "tau", i)

    # u = -m (m_term + rate term + ...), tau = -J (m_term + rate term + ...)
    check("the attitude loop's rate term removed", dt=(J[0] * ka0, J[1] * ka1, 0.0))
    check("the position loop's rate term removed", du=tuple(mass * k for k in k_pos))
    check("the attitude loop's f_xi removed", dt=(-drag0, 0.0, 0.0))
    check("the position loop's eta_d_ddot removed", du=tuple(-mass * a for a in ref[2]))
    check("the attitude loop's xi_d_ddot removed", dt=(-J[0] * xdd0, -J[1] * xdd1, 0.0))
    check("xi_d_ddot removed, attitude rate term kept, f_xi removed as well",
          dt=(-J[0] * xdd0 - drag0, -J[1] * xdd1, 0.0))
    check("both loops' rate terms removed", du=tuple(mass * k for k in k_pos), dt=(J[0] * ka0, J[1] * ka1, 0.0))
    assert set(fs.CASES) == {"everything (as the paper has it)", "the attitude loop's rate term removed",
                             "the position loop's rate term removed", "both loops' rate terms removed",
                             "the attitude loop's f_xi removed", "the position loop's eta_d_ddot removed",
                             "the attitude loop's xi_d_ddot removed",
                             "xi_d_ddot removed, attitude rate term kept, f_xi removed as well"}
