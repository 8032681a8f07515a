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


def command_names(package: str) -> dict[str, str]:
    """command name -> module name in ``package``, without importing them: a module's command
    is its name with ``-`` for ``_`` (its ``NAME``, if it has one, says the same)."""
    pkg = importlib.import_module(package)
    return {i.name.replace("_", "-"): i.name for i in sorted(pkgutil.iter_modules(pkg.__path__),
                                                             key=lambda i: i.name)
            if not i.name.startswith("_")}


def discover(package: str, only: str | None = None) -> dict[str, object]:
    """name -> module for every module of ``package`` that defines ``HELP`` (with ``only``: for
    that command alone, the others not imported)."""
    found = {}
    for name, module in command_names(package).items():
        if only is not None and name != only:
            continue
        mod = importlib.import_module(f"{package}.{module}")
        if hasattr(mod, "HELP"):
            found[getattr(mod, "NAME", name)] = mod
    return found


def _chosen(argv: list[str], names) -> str | None:
    """The command ``argv`` names (its first word that is no option), or None (no command, or
    help asked before one): then every command is imported, for the list."""
    for a in argv:
        if a in ("-h", "--help"):
            return None
        if not a.startswith("-"):
            return a if a in names else None
    return None


def add_config_args(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--config", default=default,
                   help="YAML configuration (default: the bundled configs/flight.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V",
                   help="override a config key, e.g. --set plant.mass_scale=1.3 (repeatable)")


def epilog() -> str:
    from .exit_codes import table
    return "exit codes:\n" + table().replace("%", "%%")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with ``argv``, only the command it names is imported (``offboard run``
    starts without importing the simulators' and benchmarks' command modules), the others
    are listed by name."""
    from .program import add_version_arg
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="offboard", description="ANN-TSMC offboard controller for PX4 over MAVLink, with a bundled SITL",
        epilog=epilog(), formatter_class=fmt)
    add_version_arg(parser, "offboard")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    names = command_names("offboard.commands")
    only = None if argv is None else _chosen(argv, names)
    found = discover("offboard.commands", only)
    for name in names:
        mod = found.get(name)
        if mod is None:
            if only is not None:
                sub.add_parser(name)        # a valid choice, its module not imported
            continue
        p = sub.add_parser(name, help=mod.HELP.replace("%", "%%"), description=mod.HELP,
                           epilog=epilog(), formatter_class=fmt)
        p.set_defaults(_run=mod.run)
        mod.add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .exit_codes import ExitCode
    from .program import UsageError
    from .schema import ConfigError
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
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
