"""offboard fit-inner-loop: check the simulated PX4 inner loop against your own PX4 tlog."""

from __future__ import annotations

NAME = "fit-inner-loop"
HELP = ("replay an identification tlog's SET_ATTITUDE_TARGET stream into the simulated PX4 inner "
        "loop with your vehicle's parameters; print the fit figures (exit 1 if a bar is missed)")


def add_arguments(p) -> None:
    from ..benchmarks import px4_fit
    px4_fit.add_arguments(p)


def run(args) -> int:
    from ..benchmarks import px4_fit
    return px4_fit.run(args)
