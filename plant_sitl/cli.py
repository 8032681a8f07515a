"""``plant-sitl``: the SITL on UDP, as PX4 SITL instance N would be.

    plant-sitl [--config configs/sitl.yaml] [--instance N] [--set K=V ...] [--speed K]
               [--lockstep] [--log-dir DIR] [--signing-key FILE] [--require-signing]

When ready it prints one line to stdout (``plant-sitl ready: sysid=1
offboard=127.0.0.1:14580->127.0.0.1:14540 gcs=127.0.0.1:18570->127.0.0.1:14550``); SIGINT or
SIGTERM stop it cleanly (counters printed, logs written, exit 0). With ``--log-dir`` it writes
``sitl-offboard.tlog`` and ``sitl-gcs.tlog`` (every packet in and out, one tlog per link),
``sitl_metrics.json`` and ``truth.npz``.

    plant-sitl recover-truth DIR

assembles ``DIR/truth.npz`` from the ``DIR/truth.npz.parts/`` a SITL killed without closing
(SIGKILL, a crash) leaves (plant_sitl/truth.py); exit 0, or 2 when there is nothing to
recover.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from offboard.config import ConfigError, default_config_path, load_config
from offboard.program import EXIT_USAGE, UsageError, add_version_arg

ENV_SIGNING_KEY = "MAVLINK_SIGNING_KEY_FILE"

EXIT_CODES = """exit codes:
    0  stopped by SIGINT/SIGTERM: counters printed, logs written
    1  an unexpected failure (a defect: please report the traceback)
    2  usage or environment error: bad config or argument, port in use, missing key file
       (one line, nothing written)"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="plant-sitl", description=__doc__.split("\n\n")[0],
                                epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version_arg(p, "plant-sitl")
    p.add_argument("--config", default=None,
                   help="YAML configuration (default: the bundled configs/sitl.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V",
                   help="override a config key, e.g. --set sitl.offboard_remote_port=14541")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="PX4 SITL instance 0-9: +N on the offboard ports and the GCS local port, "
                        "system id N+1")
    p.add_argument("--speed", type=float, default=1.0, metavar="K",
                   help="run K times faster than wall time (timestamps and timeouts in sim time)")
    p.add_argument("--lockstep", action="store_true",
                   help="wait for the setpoint answering each position sample (see README)")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="write DIR/sitl-offboard.tlog, DIR/sitl-gcs.tlog (one tlog per link), "
                        "DIR/sitl_metrics.json and DIR/truth.npz")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help=f"MAVLink 2 signing passphrase file (or ${ENV_SIGNING_KEY}); outgoing "
                        "frames are signed")
    p.add_argument("--require-signing", action="store_true",
                   help="drop unsigned incoming frames (except RADIO_STATUS, ADSB_VEHICLE, COLLISION)")
    return p


def load(args) -> object:
    path = args.config or default_config_path("sitl.yaml")
    overrides = list(args.overrides)
    if not 0 <= args.instance <= 9:
        raise ConfigError("--instance", f"must be 0..9 (got {args.instance})")
    if args.instance:
        # --instance adds to whatever ports the file sets
        base = load_config(path, list(args.overrides))
        n = args.instance
        overrides = list(args.overrides) + [
            f"sitl.offboard_local_port={base.sitl.offboard_local_port + n}",
            f"sitl.offboard_remote_port={base.sitl.offboard_remote_port + n}",
            f"sitl.gcs_local_port={base.sitl.gcs_local_port + n}",
            f"sitl.sysid={n + 1}"]
    return load_config(path, overrides)


_EARLY_STOP = {"requested": False}


def _early_stop(signum, frame) -> None:
    # a SIGINT/SIGTERM during start-up (imports, config) still ends in a clean exit 0
    _EARLY_STOP["requested"] = True


def recover_truth(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="plant-sitl recover-truth",
                                description="assemble DIR/truth.npz from DIR/truth.npz.parts/ "
                                            "(left by a SITL killed without closing)")
    p.add_argument("dir", metavar="DIR", help="the SITL's --log-dir")
    args = p.parse_args(argv)
    from .truth import recover
    try:
        n = recover(args.dir)
    except (FileNotFoundError, ValueError) as exc:
        print(f"plant-sitl recover-truth: {exc}", file=sys.stderr)
        return 2
    print(f"plant-sitl recover-truth: wrote {os.path.join(args.dir, 'truth.npz')} "
          f"({n} samples)")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "recover-truth":
        return recover_truth(argv[1:])
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _early_stop)
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except UsageError as exc:
        # bad config, port in use, missing key file: one line, exit 2, nothing written
        what = "configuration error: " if isinstance(exc, ConfigError) else ""
        print(f"plant-sitl: {what}{exc}", file=sys.stderr)
        return EXIT_USAGE


def _run(args) -> int:
    cfg = load(args)
    if not (args.speed > 0):
        raise ConfigError("--speed", f"must be > 0 (got {args.speed})")
    key_file = args.signing_key or os.environ.get(ENV_SIGNING_KEY)
    key = None
    if key_file:
        from offboard.transport.codec import read_signing_key_file
        key = read_signing_key_file(key_file)
    elif args.require_signing:
        raise UsageError("--require-signing needs --signing-key or $" + ENV_SIGNING_KEY)
    from .runner import SitlRunner, run_blocking
    runner = SitlRunner(cfg, speed=args.speed, lockstep=args.lockstep, log_dir=args.log_dir,
                        signing_key=key, require_signing=args.require_signing)
    return run_blocking(runner, early_stop=_EARLY_STOP)


if __name__ == "__main__":
    sys.exit(main())
