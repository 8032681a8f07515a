"""offboard demo: the main job. Starts the bundled SITL (plant-sitl) on free loopback ports with
the same configuration file, flies the configured trajectory (the paper's helix with
configs/flight.yaml) through real MAVLink/UDP, lands, stops the SITL and writes the run
directory: the daemon's records (flight.tlog, trace.csv, metrics.json, config.yaml, figures)
and, beside them, the SITL's (sitl-offboard.tlog, sitl-gcs.tlog, sitl_metrics.json, truth.npz, sitl.log) and
truth_metrics.json (ground-truth tracking error against the daemon's reference).

Timing: lockstep by default (the SITL advances one position period per setpoint, so the
result does not depend on the machine's load, and it runs faster than real time);
``--speed K`` runs the SITL in real time scaled by K instead (the daemon's loop then has to
keep up in wall time). Exit 0 only on a clean landing and disarm with the SITL stopped cleanly.
"""

from __future__ import annotations

HELP = "start plant-sitl, fly the paper's helix through MAVLink/UDP, land, write the run directory"

import json
import sys
import time
from pathlib import Path

from ..childproc import ReadyProcess

READY_PREFIX = "plant-sitl ready"
SITL_READY_TIMEOUT_S = 30.0
SITL_STOP_TIMEOUT_S = 15.0


def add_arguments(p) -> None:
    from ..cli import add_config_args
    from .run import add_signing_arg
    add_config_args(p)
    p.add_argument("--out", default=None, help="run directory (default runs/demo-<UTC time>)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", action="store_true", help="lockstep simulation (the default)")
    g.add_argument("--speed", type=float, default=None, metavar="K",
                   help="real time scaled by K instead of lockstep")
    p.add_argument("--trajectory", default=None, help="scenario.trajectory.name")
    p.add_argument("--no-plots", action="store_true", help="do not draw the figures")
    p.add_argument("--quiet", action="store_true", help="only the summary")
    add_signing_arg(p)
    p.add_argument("--proxy", default=None, metavar="SPEC",
                   help="put a fault-injection proxy between the SITL and the daemon, e.g. "
                        "loss=0.1,delay=0.02,jitter=0.005,seed=1 (times in simulation seconds; "
                        "implies --speed 1 unless --speed/--lockstep is given)")
    p.add_argument("--require-signing", action="store_true",
                   help="start the SITL with --require-signing (with --signing-key: unsigned "
                        "frames are dropped, as PX4 with signing required)")


def sitl_command(config_path, overrides, ports, log_dir, *, speed=None, signing_key=None,
                 require_signing=False) -> list[str]:
    a, b, c, d = ports
    cmd = [sys.executable, "-m", "plant_sitl", "--config", str(config_path)]
    for ov in overrides:
        cmd += ["--set", ov]
    cmd += ["--set", f"sitl.offboard_local_port={a}", "--set", f"sitl.offboard_remote_port={b}",
            "--set", f"sitl.gcs_local_port={c}", "--set", f"sitl.gcs_remote_port={d}"]
    cmd += ["--lockstep"] if speed is None else ["--speed", f"{speed:g}"]
    cmd += ["--log-dir", str(log_dir)]
    if signing_key:
        cmd += ["--signing-key", str(signing_key)]
    if require_signing:
        cmd += ["--require-signing"]
    return cmd


class Sitl(ReadyProcess):
    """The SITL subprocess: started, waited for (its ready line), stopped with SIGINT."""
    name = "plant-sitl"
    ready_prefix = READY_PREFIX

    def start(self, timeout_s: float = SITL_READY_TIMEOUT_S) -> str:
        return super().start(timeout_s)

    def stop(self, timeout_s: float = SITL_STOP_TIMEOUT_S) -> int | None:
        return super().stop(timeout_s)


def run(args) -> int:
    from ..config import default_config_path, load_config
    from ..records import ground_truth_metrics_npz
    from ..transport.endpoint import free_udp_ports
    from .run import (_have_matplotlib, default_out, draw_error_figure, fly, overrides_of,
                      print_summary, signing_key_path)

    w0 = time.monotonic()
    config_path = Path(args.config) if args.config else default_config_path("flight.yaml")
    overrides = overrides_of(args)
    ports = free_udp_ports(5)     # the SITL's four ports, and one for the proxy if there is one
    overrides_daemon = overrides + [f"daemon.connect=udpin:127.0.0.1:{ports[1]}"]
    cfg = load_config(config_path, overrides_daemon)
    # the run directory is made by fly(), once the key is read and the daemon's port bound:
    # a refusal before that (a UsageError, exit 2) leaves nothing behind
    out = Path(args.out) if args.out else default_out("demo")
    key = signing_key_path(args)
    proxy = None
    sitl_ports = ports[:4]
    if getattr(args, "proxy", None):
        from ..demo_proxy import ProxyProcess, parse_proxy_spec, wall_spec
        from ..program import UsageError
        try:
            spec, seed = parse_proxy_spec(args.proxy)
        except ValueError as exc:
            raise UsageError(f"--proxy {args.proxy!r}: {exc}") from None
        if args.speed is None and not args.lockstep:
            args.speed = 1.0          # the proxy delays in wall time: lockstep would hide it
        pport = ports[4]
        sitl_ports = (ports[0], pport, ports[2], ports[3])   # SITL -> proxy -> daemon
        proxy = ProxyProcess(wall_spec(spec, args.speed or 1.0), seed, pport, ports[1], out)
    if getattr(args, "require_signing", False) and not key:
        print("offboard demo: --require-signing needs --signing-key (or $MAVLINK_SIGNING_KEY_FILE)",
              file=sys.stderr)
        return 2
    sitl = Sitl(sitl_command(config_path, overrides, sitl_ports, out, speed=args.speed,
                             signing_key=key, require_signing=getattr(args, "require_signing", False)),
                out / "sitl.log")
    mode = "lockstep" if args.speed is None else f"speed x{args.speed:g}"
    if proxy is not None:
        mode += f", through a proxy ({spec.describe()}, seed {seed})"
    if not args.quiet:
        print(f"offboard demo: {config_path} ({mode}), run directory {out}", flush=True)

    times = {"start": w0}

    def ready(_ep):
        # the daemon's port is bound: nothing the SITL sends from its boot on is lost
        if proxy is not None:
            pline = proxy.start()
            if not args.quiet:
                print(pline, flush=True)
        line = sitl.start()
        times["sitl_ready"] = time.monotonic()
        if not args.quiet:
            print(line, flush=True)

    async def drain(ep):
        # exact accounting at the end: the SITL stops first, while the daemon still reads.
        # Once the SITL's offboard socket is closed (or it exited) nothing more can come;
        # what it sent is then in our receive queue (or counted in our socket's kernel drops),
        # and we read the queue empty before our socket closes. The daemon, done, sends
        # nothing more; what it sent before is read by the SITL before it closes its socket.
        import asyncio
        from ..transport.endpoint import udp_port_bound
        loop = asyncio.get_running_loop()
        times["flight_done"] = time.monotonic()
        sitl.interrupt()
        t_end = loop.time() + SITL_STOP_TIMEOUT_S
        closed = False
        while loop.time() < t_end:
            if sitl.proc is None or sitl.proc.poll() is not None \
                    or udp_port_bound(sitl_ports[0], "127.0.0.1") is False:
                closed = True
                break
            await asyncio.sleep(0.005)
        sent_at_close = ep.sent                 # (the demo's link is UDP: ep is its endpoint)
        while ep.queued_bytes() > 0 and loop.time() < t_end + 1.0:
            await asyncio.sleep(0)
        return {"peer_closed_before_ours": closed, "queue_left": ep.queued_bytes(),
                "sent_after_peer_closed": ep.sent - sent_at_close}

    def after_flight(_core):
        times.setdefault("flight_done", time.monotonic())
        sitl.interrupt()          # the SITL writes its logs while we write ours

    sitl_rc = None
    try:
        core, m = fly(cfg, cfg.daemon.connect, out, signing_key_file=key,
                      plots=not args.no_plots, quiet=args.quiet, ready=ready,
                      after_flight=after_flight, drain=drain if proxy is None else None,
                      error_figure=False)
        times["records_done"] = time.monotonic()
    except RuntimeError as exc:
        print(f"offboard demo: {exc}", file=sys.stderr)
        sitl.stop()
        return 1
    finally:
        sitl_rc = sitl.stop()
        if proxy is not None:
            proxy.stop()
    truth = None
    truth_path = out / "truth.npz"
    if truth_path.is_file():
        truth = ground_truth_metrics_npz(core, truth_path)     # chunk by chunk
        (out / "truth_metrics.json").write_text(json.dumps(truth, indent=2) + "\n")
        m["ground_truth"] = truth
        mfile = out / "metrics.json"
        saved = json.loads(mfile.read_text())
        saved["ground_truth"] = truth
        mfile.write_text(json.dumps(saved, indent=2) + "\n")
    m.setdefault("_files", [])
    if not args.no_plots and _have_matplotlib():      # Fig. 7, ground truth beside telemetry
        m["_files"] = m["_files"] + draw_error_figure(out, core, out / "trace.csv",
                                                      truth_path if truth is not None else None)
    wall = time.monotonic() - w0
    m["_files"] = m["_files"] + sorted(f for f in ("sitl-offboard.tlog", "sitl-gcs.tlog", "sitl_metrics.json", "truth.npz",
                                                   "truth_metrics.json", "sitl.log", "proxy.json",
                                                   "proxy.log")
                                       if (out / f).is_file())
    times["end"] = time.monotonic()
    split = ", ".join(f"{a} {times[b] - times[a0]:.1f} s" for a, a0, b in (
        ("start-up", "start", "sitl_ready"), ("flight", "sitl_ready", "flight_done"),
        ("records", "flight_done", "records_done"), ("SITL stop + truth", "records_done", "end"))
        if a0 in times and b in times)
    print(f"offboard demo: {mode}, {wall:.1f} s wall ({split}), SITL exit {sitl_rc}")
    print_summary(m, out, truth)
    ok = core.exit_code == 0 and sitl_rc == 0 and truth is not None
    if not ok and core.exit_code == 0:
        print("offboard demo: the flight was clean but the SITL did not stop cleanly or left no "
              "truth.npz", file=sys.stderr)
    if truth is None and (out / "truth.npz.parts").is_dir():
        print(f"offboard demo: the SITL left its ground truth in parts: "
              f"plant-sitl recover-truth {out} assembles truth.npz", file=sys.stderr)
    return 0 if ok else (core.exit_code or 1)
