"""The ``offboard`` command line.

Each subcommand is a module ``offboard.commands.<name>`` with ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``; modules are discovered, so adding a
command touches no shared file. Command modules import heavy or simulating code (``plant_sitl``)
only inside ``run``; the daemon never imports ``plant_sitl``.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys


def discover(package: str) -> dict[str, object]:
    """name -> module for every module of ``package`` that defines ``HELP``."""
    pkg = importlib.import_module(package)
    found = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{package}.{info.name}")
        if hasattr(mod, "HELP"):
            found[getattr(mod, "NAME", info.name)] = mod
    return found


def add_config_args(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--config", default=default,
                   help="YAML configuration (default: the bundled configs/flight.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V",
                   help="override a config key, e.g. --set plant.mass_scale=1.3 (repeatable)")


def epilog() -> str:
    from .exit_codes import table
    return "exit codes:\n" + table().replace("%", "%%")


def build_parser() -> argparse.ArgumentParser:
    from .program import add_version_arg
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="offboard", description="ANN-TSMC offboard controller for PX4 over MAVLink, with a bundled SITL",
        epilog=epilog(), formatter_class=fmt)
    add_version_arg(parser, "offboard")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, mod in discover("offboard.commands").items():
        p = sub.add_parser(name, help=mod.HELP.replace("%", "%%"), description=mod.HELP,
                           epilog=epilog(), formatter_class=fmt)
        p.set_defaults(_run=mod.run)
        mod.add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .exit_codes import ExitCode
    from .program import UsageError
    from .schema import ConfigError
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        # bad config or input, port in use, missing file or device: one line, exit 2
        what = "configuration error: " if isinstance(exc, ConfigError) else ""
        print(f"offboard {args.command}: {what}{exc}", file=sys.stderr)
        return ExitCode.USAGE
    except KeyboardInterrupt:
        print(f"offboard {args.command}: interrupted", file=sys.stderr)
        return ExitCode.INTERRUPTED
    except BrokenPipeError:          # `offboard ... | head`: the reader left, nothing to report
        sys.stderr.close()
        return ExitCode.BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
