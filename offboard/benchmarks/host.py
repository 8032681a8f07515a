"""What the host did to a real-time measurement: the CPU time the hypervisor took (steal).

On a virtual machine the hypervisor can stop a virtual CPU to run another guest; the guest's
processes then wait without running (``steal`` in /proc/stat). A latency tail or a CPU figure
measured while that happened says as much about the host as about the program, so the
real-time benchmarks print it beside their figures.
"""

from __future__ import annotations

from typing import Optional


def cpu_times(path: str = "/proc/stat") -> Optional[tuple[int, int]]:
    """(steal, total) clock ticks of all CPUs since boot (Linux /proc/stat), or None."""
    try:
        with open(path) as f:
            cols = f.readline().split()
    except OSError:
        return None
    if not cols or cols[0] != "cpu" or len(cols) < 9:
        return None
    vals = [int(c) for c in cols[1:9]]    # user nice system idle iowait irq softirq steal
    return vals[7], sum(vals)


class StealMeter:
    """Steal over an interval: ``start()``, then ``fraction()`` (of all CPUs' time since)."""

    def __init__(self, path: str = "/proc/stat"):
        self.path = path
        self._t0 = None

    def start(self) -> "StealMeter":
        self._t0 = cpu_times(self.path)
        return self

    def fraction(self) -> Optional[float]:
        t1 = cpu_times(self.path)
        if self._t0 is None or t1 is None or t1[1] <= self._t0[1]:
            return None
        return (t1[0] - self._t0[0]) / (t1[1] - self._t0[1])

    def line(self) -> str:
        f = self.fraction()
        if f is None:
            return "host steal: n/a (no /proc/stat)"
        return (f"host steal {100 * f:.1f} % of the machine's CPU time during the run (time the "
                f"hypervisor ran other guests; real-time figures worsen with it)")
