"""offboard bench NAME: print the figures of a benchmark."""

from __future__ import annotations

import importlib

BENCHMARKS = {
    "sim": ("offboard.benchmarks.sim", "in-process simulation speed: real-time factor, per-step costs"),
}


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="benchmark", metavar="BENCHMARK")
    sub.required = True
    for name, (module, help_) in BENCHMARKS.items():
        bp = sub.add_parser(name, help=help_, description=help_)
        bp.set_defaults(_bench=module)
        importlib.import_module(module).add_arguments(bp)


def run(args) -> int:
    return int(importlib.import_module(args._bench).run(args) or 0)
