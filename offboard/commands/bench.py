"""offboard bench NAME: print the figures of a benchmark (modules of offboard.benchmarks)."""

from __future__ import annotations

HELP = "benchmarks that print figures (sim, ...); not tests"


def add_arguments(p) -> None:
    from ..cli import discover
    sub = p.add_subparsers(dest="benchmark", metavar="BENCHMARK")
    sub.required = True
    for name, mod in discover("offboard.benchmarks").items():
        bp = sub.add_parser(name, help=mod.HELP.replace("%", "%%"), description=mod.HELP)
        bp.set_defaults(_bench=mod.run)
        mod.add_arguments(bp)


def run(args) -> int:
    return int(args._bench(args) or 0)
