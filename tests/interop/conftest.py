"""MAVSDK-Python (mavsdk 4.x, the native ctypes binding; extra ``interop``) against plant-sitl.

``sitl``: a plant-sitl process at ``--speed 1`` on free loopback ports (MAVSDK keeps wall-clock
timeouts, so these flights run in real time: the standing lockstep rule is waived for them).
``mavsdk_run``: runs a module-level ``async def body(system)`` with a MAVSDK System connected to
that SITL's offboard link (``udpin://127.0.0.1:<port>``) in its own process, bounded by a
wall-clock timeout."""
from __future__ import annotations

import asyncio
import faulthandler
import importlib
import os
import subprocess
import sys
import traceback

import pytest

from tests.sitl.udp_client import REPO, SitlProcess

mavsdk = pytest.importorskip("mavsdk", reason="the interop extra: pip install -e '.[interop]'")


def sitl_log_dir(sitl):
    return sitl.log_dir


@pytest.fixture
def sitl(tmp_path):
    p = SitlProcess("--speed", "1", log_dir=tmp_path)
    p.log_dir = tmp_path
    try:
        yield p
    finally:
        rc = p.stop()
        assert rc == 0, p.err[-2000:]


_KEEP = []


async def _with_system(body, port, timeout_s):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    m = Mavsdk(cfg)
    _KEEP.append(m)       # never collected: MAVSDK 4.1's destroy() can deadlock (see below)
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = await m.first_autopilot(timeout_s=10.0)
    assert system is not None, "MAVSDK found no autopilot"
    return await asyncio.wait_for(body(system), timeout_s)


def session_main(module: str, name: str, port: str, timeout_s: str) -> None:
    """The child process: run one body, print its traceback on failure, exit 0 / 1."""
    code = 0
    faulthandler.dump_traceback_later(float(timeout_s) + 15.0, exit=True)   # where it hung
    try:
        body = getattr(importlib.import_module(module), name)
        asyncio.run(_with_system(body, int(port), float(timeout_s)))
    except BaseException:              # noqa: BLE001 - reported to the parent
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    # MAVSDK 4.1's Mavsdk.destroy() can deadlock in its callback thread: the session's
    # process ends without it (neither the SITL nor the test depends on it)
    os._exit(code)


@pytest.fixture
def mavsdk_run(sitl):
    """Run a module-level ``async def body(system)`` in its own Python process with a MAVSDK
    System connected to the SITL's offboard link; fail with the body's traceback, or after
    ``timeout_s`` + 20 s (the process is killed)."""
    def run(body, timeout_s: float = 60.0):
        code = (f"from tests.interop.conftest import session_main; "
                f"session_main({body.__module__!r}, {body.__name__!r}, '{sitl.ports[1]}', '{timeout_s}')")
        log = sitl_log_dir(sitl) / f"mavsdk_{body.__name__}.log"
        with open(log, "w") as out:
            proc = subprocess.Popen([sys.executable, "-c", code], cwd=str(REPO), stdin=subprocess.DEVNULL,
                                    stdout=out, stderr=subprocess.STDOUT)
            try:
                proc.wait(timeout=timeout_s + 20.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                raise AssertionError(f"the MAVSDK session did not finish in {timeout_s + 20.0} s:\n"
                                     + _tail(log.read_text())) from None
        if proc.returncode != 0:
            raise AssertionError(f"MAVSDK session failed (exit {proc.returncode}):\n{_tail(log.read_text())}")
    return run


def _tail(out: str, n: int = 60) -> str:
    lines = [ln for ln in out.splitlines() if "|Debug]" not in ln]
    return "\n".join(lines[-n:])


async def until(pred, timeout_s: float, what: str, every_s: float = 0.2):
    """Poll ``await pred()`` until it is true; fail naming ``what`` after ``timeout_s``."""
    loop = asyncio.get_running_loop()
    t_end = loop.time() + timeout_s
    last = None
    while loop.time() < t_end:
        last = await pred()
        if last:
            return last
        await asyncio.sleep(every_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what} (last: {last!r})")


async def arm_when_ready(action, timeout_s: float = 15.0):
    """Arm, retrying while the SITL refuses it after boot (as PX4's estimator settles)."""
    from mavsdk.asyncio.plugins.action import ActionError
    loop = asyncio.get_running_loop()
    t_end = loop.time() + timeout_s
    while True:
        try:
            await action.arm()
            return
        except ActionError:
            if loop.time() > t_end:
                raise
            await asyncio.sleep(0.5)
