"""Speed of the in-process closed loop (``offboard bench sim``).

Prints, for each configuration, the simulation loop's wall time and real-time factor over
several fresh runs, and the per-call cost of the plant step (RK4 + mixer), the attitude law
and the position law, each replayed on the inputs it saw in a real run.
"""

from __future__ import annotations

HELP = "in-process simulation speed: real-time factor and per-step costs"

import statistics
import time

from ..program import count


def add_arguments(p) -> None:
    p.add_argument("--configs", default=None,
                   help="comma-separated config files (default: bundled paper.yaml,flight.yaml)")
    p.add_argument("--repeat", type=count, default=5, help="runs per configuration")
    p.add_argument("--controller", default="ann-tsmc")
    p.add_argument("--backends", default="python,jit",
                   help="comma-separated loops to time: python (plain CPython), jit (numba, extra 'fast')")


def _per_call(fn, calls, repeat=3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for a in calls:
            fn(*a)
        best = min(best, (time.perf_counter() - t0) / max(len(calls), 1))
    return best * 1e6


def _law_us(law, inputs, dt: float) -> float:
    """us per ``law.step`` over ``inputs`` ((measurement, reference) pairs), its state carried."""
    state = [law.initial_state()]

    def call(meas, ref):
        state[0] = law.step(state[0], meas, ref, dt)[1]
    return _per_call(call, inputs)


def bench_compiled(cfg, controller: str, repeat: int) -> dict | str:
    """wall_s of the compiled loop over ``repeat`` fresh runs, or why it cannot run."""
    from offline_sim.sim import compiled_unavailable, run_compiled
    why = compiled_unavailable(cfg, controller)
    if why:
        return why
    walls, loads = [], []
    for _ in range(repeat):
        res, load_s = run_compiled(cfg, controller)
        walls.append(res.metrics["wall_s"])
        loads.append(load_s)
    return dict(walls=walls, first_load_s=loads[0])


def bench_config(path, controller: str, repeat: int, backends=("python", "jit")) -> dict:
    from ..config import load_config
    from ..control import AttitudeThrustCmd, build_attitude_law, build_position_law
    from ..trajectory import make_trajectory
    from plant_sitl.dynamics import Rk4Plant, mix_rotors, mixer_geometry, plant_params
    from offline_sim.sim import run as simulate
    cfg = load_config(path)
    walls = []
    for _ in range(repeat):
        res = simulate(cfg, controller)
        walls.append(res.metrics["wall_s"])
    jit = bench_compiled(cfg, controller, repeat) if "jit" in backends else None
    sim_s = res.metrics["sim_s"]
    tr = res.trace
    st = tr["state"]
    dt = 1.0 / cfg.sim.plant_rate_hz
    # replay the run's own inputs through each piece
    P = plant_params(cfg.plant)
    plant = Rk4Plant(P, dt)
    idx = tr["att_state_idx"]
    n = min(len(idx), 5000)
    att_cmds = [AttitudeThrustCmd(*row[:3], th) for row, th in zip(tr["att_ref"][:n].tolist(), tr["thrust_cmd"][:n].tolist())]
    states = [tuple(x) for x in st[:len(st) - 1][:n].tolist()]
    torques = [tuple(t) for t in tr["torque_cmd"][:n].tolist()]
    d0 = (0.0,) * 6
    geo = tuple(mixer_geometry(P))

    def plant_call(x, th, tq):           # as offline_sim/sim.py calls them
        ut, uph, uth, ups, ob, _ = mix_rotors(geo, th, tq[0], tq[1], tq[2])
        return plant.step(x, (ut, uph, uth, ups, ob), d0)
    plant_us = _per_call(plant_call, [(s, c.thrust_n, q) for s, c, q in zip(states, att_cmds, torques)])
    att = build_attitude_law(controller, cfg.attitude_controller, cfg.plant, cfg.baselines)
    att_inputs = [((tuple(st[k, 6:9]), tuple(st[k, 9:12])), c) for k, c in zip(idx[:n].tolist(), att_cmds)]
    att_us = _law_us(att, att_inputs, 1.0 / cfg.attitude_controller.rate_hz)
    pos = build_position_law(controller, cfg.position_controller, cfg.vehicle, cfg.baselines)
    traj = make_trajectory(cfg.scenario.trajectory)
    pidx = (tr["pos_t"] / dt).round().astype(int)[:n]
    pos_inputs = [((tuple(st[k, 0:3]), tuple(st[k, 3:6]), float(st[k, 8])), traj(k * dt)) for k in pidx.tolist()]
    pos_us = _law_us(pos, pos_inputs, 1.0 / cfg.position_controller.rate_hz)
    return dict(config=str(path), sim_s=sim_s, walls=walls, plant_hz=cfg.sim.plant_rate_hz,
                att_hz=cfg.attitude_controller.rate_hz, pos_hz=cfg.position_controller.rate_hz,
                plant_us=plant_us, att_us=att_us, pos_us=pos_us, jit=jit)


def host_reference_s(n: int = 2_000_000, repeat: int = 3) -> float:
    """Seconds for a fixed pure-Python loop (best of ``repeat``): how fast this interpreter on
    this host is right now, so that wall times measured on different days can be compared."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        s = 0
        for i in range(n):
            s += i
        best = min(best, time.perf_counter() - t0)
    return best


def run(args) -> int:
    from ..config import default_config_path
    paths = (args.configs.split(",") if args.configs else
             [default_config_path("paper.yaml"), default_config_path("flight.yaml")])
    print(f"host reference: 2M-iteration Python loop {host_reference_s():.3f} s (best of 3)")
    backends = tuple(b.strip() for b in args.backends.split(",") if b.strip())
    for b in backends:
        if b not in ("python", "jit"):
            print(f"offboard bench sim: unknown backend {b!r} (python, jit)")
            return 2
    for path in paths:
        r = bench_config(path, args.controller, args.repeat, backends)
        print(f"{r['config']}: {args.controller}, {r['sim_s']:.1f} s simulated "
              f"(plant {r['plant_hz']:g} Hz, attitude {r['att_hz']:g} Hz, position {r['pos_hz']:g} Hz)")
        steps = r["sim_s"] * r["plant_hz"]
        if "python" in backends:
            _print_walls("python", r["walls"], r["sim_s"], steps)
            print(f"    per call: plant RK4 + mixer {r['plant_us']:.2f} us, attitude law {r['att_us']:.2f} us, "
                  f"position law {r['pos_us']:.2f} us")
        jit = r["jit"]
        if isinstance(jit, dict):
            _print_walls("jit", jit["walls"], r["sim_s"], steps)
            print(f"    compiled loop loaded in {jit['first_load_s']:.2f} s before the first run's clock")
        elif jit is not None:
            print(f"  jit: not run: {jit}")
    return 0


def _print_walls(name: str, w: list, sim_s: float, steps: float) -> None:
    med, best = statistics.median(w), min(w)
    print(f"  {name:6s} wall_s over {len(w)} runs: median {med:.3f} s, best {best:.3f} s, worst {max(w):.3f} s"
          f"  ->  real-time factor median {sim_s / med:.1f}x, best {sim_s / best:.1f}x;"
          f" per plant step {med / steps * 1e6:.2f} us")
