"""The ``offboard`` command line. Each subcommand lives in ``offboard.commands.<module>`` with
``add_arguments(parser)`` and ``run(args) -> int``, and is imported only when it runs (the
simulating commands import ``plant_sitl`` lazily; the daemon never does)."""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS = {
    "sim": ("offboard.commands.sim", "closed loop in one process (no network): trace, metrics, figures"),
    "compare": ("offboard.commands.compare", "every controller on the same scenario, one table"),
    "bench": ("offboard.commands.bench", "benchmarks: sim (real-time factor and per-step costs)"),
}


def add_config_args(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--config", default=default,
                   help="YAML configuration (default: the bundled configs/flight.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V",
                   help="override a config key, e.g. --set plant.mass_scale=1.3 (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="offboard", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .schema import ConfigError
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except ConfigError as exc:
        print(f"offboard {args.command}: configuration error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"offboard {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
