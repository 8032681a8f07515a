"""The shell around :class:`plant_sitl.server.SitlServer`: sockets, pacing, logs.

Its loop is its own: a :class:`offboard.transport.poller.Poller` (``select`` over the two
links' sockets and a signal wake-up), not asyncio, whose machinery cost about 2.5-3 times
as much CPU per wake-up here (see that module), and the SITL wakes 100 times a second.

Pacing. Simulation time follows ``speed`` x wall time on an absolute schedule (drift
correction: the target is always ``sim0 + speed (wall - wall0)``, never a sum of sleeps).
Each wake-up steps the plant up to the target, rounded down to whole slices of
``GRID_SIM_S`` (the autopilot's tick period: a slice runs from one tick to the next, so it
lags the schedule by less than a slice, never more), and sends what fell due, a slice per
batch with the sockets served between them (a SITL that fell
behind catches up slice by slice, never running the vehicle on one setpoint for longer than
a slice). Falling more than ``OVERRUN_S`` of simulation time behind counts an overrun (once
until it has caught up), and a backlog beyond ``REBASE_S`` is dropped (the schedule is
rebased; ``rebases`` counts it).

Each wake-up steps the plant in segments (``SitlServer.advance``: as many steps as a
step-by-step loop would take, in one call per autopilot tick or stream emission; the vehicle
steps compiled when ``sitl.physics_backend`` gives jit) and reads the datagrams that arrived
while the loop slept first: they are handled at the same simulation time as on arrival (the
simulation does not advance while the loop sleeps), in the wake-up that steps the plant
instead of one wake-up each; lockstep waits and the stop read them as they arrive. What a
wake-up queued goes out link by link, one datagram per message, logged to the tlog as a batch.

Lockstep (``--lockstep``). After publishing the LOCAL_POSITION_NED sample for simulation time
t on the offboard link, the SITL waits for a valid setpoint stamped with time_boot_ms >= t,
but only while valid setpoints have arrived within the last COM_OF_LOSS_T of simulation time,
the last of them from a client that stamps vehicle time (``lockstep.py``: a client that stamps
its own clock, as MAVSDK does, is not locked to; the SITL says so once, naming it), and never
longer than ``LOCKSTEP_WAIT_S`` of wall time. While it is locked it does not pace
(it runs as fast as the setpoints come); otherwise it runs free at ``speed``, so silence still
leads to the failsafe.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Callable

from offboard.transport.clock import MonotonicClock
from offboard.transport.endpoint import DatagramEndpoint
from offboard.transport.poller import Poller
from offboard.transport.tlog import TlogWriter

from .server import SitlServer
from .truth import TruthRecorder

LOCKSTEP_WAIT_S = 0.2
OVERRUN_S = 0.02
CATCHUP_S = 0.005
REBASE_S = 0.5
GRID_SIM_S = 0.01          # simulation time per wake-up when the SITL keeps up
MAX_SLEEP_S = 0.01
MIN_SLEEP_S = 0.001
DRAIN_MAX_ROUNDS = 1000
# --log-dir: one tlog per link, each with that link's frames in and out only
TLOG_NAMES = {"offboard": "sitl-offboard.tlog", "gcs": "sitl-gcs.tlog"}


class SitlRunner:
    def __init__(self, cfg, *, speed: float = 1.0, lockstep: bool = False,
                 log_dir: str | Path | None = None, signing_key: bytes | None = None,
                 require_signing: bool = False, log: Callable[[str], None] | None = None):
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError("speed must be > 0")
        self.cfg = cfg
        self.speed = float(speed)
        self.lockstep = lockstep
        self.log_dir = Path(log_dir) if log_dir else None
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.wall = MonotonicClock()
        # one tlog per link (TLOG_NAMES), as QGC and MAVProxy record one link each, so each
        # holds one sequence counter per direction (pymavlink's mavloss reads it); opened by
        # open(), once the ports are bound. Incoming packets are logged as the server reads
        # them; outgoing ones by _flush, each batch with one timestamp
        self.tlogs: dict[str, TlogWriter] = {}
        self.server = SitlServer(cfg, unix_epoch_us=self.wall.wall_us(),
                                 packet_log=self._log_packet if self.log_dir is not None else None,
                                 log_outgoing=False)
        if signing_key is not None:
            for link in self.server.links.values():
                link.codec.setup_signing(signing_key, now_us=self.wall.wall_us(),
                                         require_signing=require_signing)
        self.endpoints: dict[str, DatagramEndpoint] = {}
        self.stats = {"overruns": 0, "rebases": 0, "rebased_s": 0.0, "wakeups": 0,
                      "lockstep_waits": 0, "lockstep_timeouts": 0, "lockstep_wait_wall_s": 0.0,
                      "sent_datagrams": 0, "send_errors": 0}
        self.timeout_sim_s: list[float] = []     # simulation times of lockstep timeouts
        self.endpoint_stats: dict[str, dict] = {}  # per link, at the close of its socket
        self._want_ms: int | None = None
        self._sp_arrived = False           # the setpoint a lockstep wait waits for arrived
        self._stop = False
        self.poller = Poller()
        self.wall_start = 0.0
        self.wall_end = 0.0
        self.cpu_start = 0.0
        self.cpu_end = 0.0

    # ------------------------------------------------------------------ I/O glue
    def _log_packet(self, direction: str, link: str, frame: bytes) -> None:
        self.tlogs[link].write(self.wall.wall_us(), frame)

    def _on_datagram(self, link: str):
        def cb(data: bytes, addr, t: float) -> None:
            self.server.receive(link, data)
            if self.server.stamps.notes:
                self._lockstep_notes()
            self._flush()
            if self._want_ms is not None and self.server.ap.last_sp_stamp_ms >= self._want_ms:
                self._sp_arrived = True
        return cb

    def _lockstep_notes(self) -> None:
        """Once per client judged not to stamp vehicle time (lockstep.py): say so."""
        notes = self.server.stamps.notes
        if self.lockstep:
            for note in notes:
                self.log(f"plant-sitl: {note} (x{self.speed:g})")
        notes.clear()

    def _read_inputs(self) -> None:
        for ep in self.endpoints.values():
            ep.read_now()

    def _flush(self) -> None:
        """Send what the server queued, link by link in order, one datagram per message."""
        for name, link in self.server.links.items():
            out = link.out
            if out:
                tlog = self.tlogs.get(name)
                if tlog is not None:
                    tlog.write_many(self.wall.wall_us(), out)
                ep = self.endpoints.get(name)
                sent = ep.sendto_many(out) if ep is not None else 0
                st = self.stats
                st["sent_datagrams"] += sent
                st["send_errors"] += len(out) - sent
                out.clear()

    def open(self) -> None:
        """Bind both links' ports, then open the logs: a port in use raises
        :class:`~offboard.transport.endpoint.BindError` (nothing bound stays bound, nothing
        is written)."""
        sc = self.cfg.sitl
        try:
            for link, lport, rport, key in (
                    ("offboard", sc.offboard_local_port, sc.offboard_remote_port, "offboard_local_port"),
                    ("gcs", sc.gcs_local_port, sc.gcs_remote_port, "gcs_local_port")):
                self.endpoints[link] = DatagramEndpoint.bind(
                    (sc.bind_host, lport), self._on_datagram(link), self.wall.now,
                    remote=(sc.remote_host, rport), adopt_peer=True, loop=self.poller,
                    in_use_hint=f"is another plant-sitl or PX4 SITL instance running? Run this "
                                f"one as --instance N (1..9), or --set sitl.{key}=P")
        except BaseException:
            for ep in self.endpoints.values():
                ep.close()
            self.endpoints.clear()
            raise
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self.tlogs = {link: TlogWriter(self.log_dir / TLOG_NAMES[link]) for link in TLOG_NAMES}
            self.server.truth = TruthRecorder(self.log_dir / "truth.npz")   # streamed to disk

    def ready_line(self) -> str:
        sc = self.cfg.sitl
        o = self.endpoints["offboard"].local
        g = self.endpoints["gcs"].local
        return (f"plant-sitl ready: sysid={sc.sysid} offboard={o[0]}:{o[1]}->{sc.remote_host}:"
                f"{sc.offboard_remote_port} gcs={g[0]}:{g[1]}->{sc.remote_host}:{sc.gcs_remote_port}"
                f" physics={self.server.physics_backend}")

    def stop(self) -> None:
        """Stop at the next check (a signal handler may call it: it only sets a flag; the
        poller's signal wake-up ends a wait at once)."""
        self._stop = True

    # ------------------------------------------------------------------ the loop
    def run(self, ready: Callable[[str], None] | None = None,
            until_sim_s: float | None = None) -> None:
        clock = time.monotonic
        wait = self.poller.wait
        self.open()
        if ready is not None:
            ready(self.ready_line())
        srv = self.server
        self.wall_start = clock()
        self.cpu_start = time.process_time()
        wall0, sim0 = self.wall_start, srv.t_s
        next_status = self.wall_start + self.cfg.sitl.status_every_s
        grid = min(MAX_SLEEP_S, max(MIN_SLEEP_S, GRID_SIM_S / self.speed))    # wall seconds
        # a batch steps at most GRID_SIM_S of simulation time: one that is behind the schedule
        # catches up in such slices, sending telemetry and reading setpoints between them, so
        # the closed loop never runs blind for longer than a slice however far behind it is
        slice_steps = max(1, int(round(GRID_SIM_S / srv.clock.dt_s)))
        sclock = srv.clock

        def due_k() -> int:
            # the schedule (sim0 + speed (wall - wall0)) in plant steps, down to the grid of
            # whole slices: a wake-up steps whole slices from one autopilot tick to the next
            # (one kernel call, not two split at a tick), lagging the schedule by less than
            # a slice (never drifting: the schedule is absolute)
            k = sclock.k + srv.steps_until(sim0 + (clock() - wall0) * self.speed)
            return k - k % slice_steps
        overrun = False
        # datagrams are read when the loop has slept (at the simulation time they would have
        # been handled at on arrival: the simulation does not advance while it sleeps), in
        # the wake-up that steps the plant, instead of one wake-up each; lockstep waits and
        # the stop read them as they arrive
        for ep in self.endpoints.values():
            ep.pause_reading()
        slept = False
        try:
            while not self._stop:
                if slept:
                    self._read_inputs()
                    slept = False
                if until_sim_s is not None and srv.t_s >= until_sim_s:
                    break
                self.stats["wakeups"] += 1
                target_k = due_k()
                locked = False
                n = 0
                while True:
                    engaged = self.lockstep and srv.lockstep_engaged()
                    if not engaged and (sclock.k >= target_k or n >= slice_steps):
                        break
                    if until_sim_s is not None and srv.t_s >= until_sim_s:
                        break
                    # one segment of as many steps as a step-by-step loop would take before
                    # its next check could change (up to the target or the end of the slice,
                    # the end of the lockstep engagement, the next yield, until_sim_s); the
                    # server ends it earlier at its next tick or stream emission
                    if engaged:
                        m = min(srv.lockstep_steps_left(), 200 - n % 200)
                    else:
                        m = min(target_k - sclock.k, slice_steps - n)
                    if until_sim_s is not None:
                        m = min(m, srv.steps_until(until_sim_s))
                    n += srv.advance(max(1, m), stop_at_sample=engaged)
                    if engaged and srv.pos_sample_ms is not None:
                        locked = True
                        self._lockstep_wait(srv.pos_sample_ms)
                        if self._stop:
                            break
                    elif engaged and n % 200 == 0:
                        self._flush()
                        wait(0)                     # let a signal (and a send backlog) in
                        self._read_inputs()
                self._flush()
                if self.cfg.sitl.status_every_s > 0 and clock() >= next_status:
                    next_status = clock() + self.cfg.sitl.status_every_s
                    self.log("plant-sitl status: " + self.status_line())
                if locked:
                    # after running locked, resume free-running pacing from here
                    wall0, sim0 = clock(), srv.t_s
                    continue
                # how far behind the schedule the batch left us (the schedule moved on while
                # it ran): an overrun; a backlog beyond REBASE_S is dropped, not caught up
                behind = max(0, due_k() - sclock.k) * sclock.dt_s
                if behind > OVERRUN_S and not overrun:
                    self.stats["overruns"] += 1         # once per episode, however many slices
                    overrun = True
                elif behind <= CATCHUP_S:
                    overrun = False
                if behind > REBASE_S:
                    self.stats["rebases"] += 1
                    self.stats["rebased_s"] += behind
                    wall0, sim0 = clock(), srv.t_s
                    behind = 0.0
                if behind > CATCHUP_S:
                    wait(0)                         # catch up at once (but let I/O in)
                    slept = True
                    continue
                # wake on a fixed grid of GRID_SIM_S of simulation time (a wake-up costs about
                # as much as 5 plant steps here), each stepping the plant up to the schedule and
                # sending what fell due: at --speed K the same batches of simulation time as at
                # real time (telemetry leaves, and setpoints take effect, every GRID_SIM_S of
                # simulation time), K times as many per wall second, down to MIN_SLEEP_S
                sleep = grid - ((clock() - wall0) % grid)
                wait(max(MIN_SLEEP_S, sleep))       # a signal ends it at once
                slept = True
        finally:
            self.wall_end = clock()
            self.cpu_end = time.process_time()
            self._flush()
            self._drain_inputs()
            for link, ep in self.endpoints.items():
                self.endpoint_stats[link] = {"received": ep.received, "sent": ep.sent,
                                             "send_errors": ep.send_errors,
                                             "kernel_drops": ep.kernel_drops()}
                ep.close()
            self.poller.close()

    def _drain_inputs(self) -> None:
        """Before the sockets close: handle what is already in their receive queues (and send
        the answers), so that nothing a peer sent before the stop is lost unread; bounded
        (a peer that keeps sending does not hold the stop up)."""
        for ep in self.endpoints.values():
            ep.resume_reading()
        for _ in range(DRAIN_MAX_ROUNDS):
            if all(ep.queued_bytes() <= 0 for ep in self.endpoints.values()):
                break
            self.poller.wait(0)
        self._flush()

    def _lockstep_wait(self, ms: int) -> None:
        srv = self.server
        self._flush()
        if srv.ap.last_sp_stamp_ms >= ms:
            return
        self.stats["lockstep_waits"] += 1
        self._want_ms = ms
        self._sp_arrived = False
        t0 = time.monotonic()
        deadline = t0 + LOCKSTEP_WAIT_S
        eps = self.endpoints.values()
        for ep in eps:
            ep.resume_reading()
        try:
            while not (self._sp_arrived or self._stop):
                left = deadline - time.monotonic()
                if left <= 0.0:
                    self.stats["lockstep_timeouts"] += 1
                    if len(self.timeout_sim_s) < 1000:
                        self.timeout_sim_s.append(srv.t_s)
                    break
                self.poller.wait(left)
        finally:
            for ep in eps:
                ep.pause_reading()
            self._want_ms = None
            self.stats["lockstep_wait_wall_s"] += time.monotonic() - t0

    # ------------------------------------------------------------------ reporting
    def timing(self) -> dict:
        wall = max(self.wall_end - self.wall_start, 1e-9)
        return {"wall_s": wall, "sim_s": self.server.t_s, "speed_achieved": self.server.t_s / wall,
                "cpu_s": self.cpu_end - self.cpu_start,
                "cpu_fraction_of_one_core": (self.cpu_end - self.cpu_start) / wall,
                **self.stats, "endpoints": self.endpoint_stats}

    def status_line(self) -> str:
        s = self.stats
        return (self.server.counters_line()
                + f" | overruns={s['overruns']} rebases={s['rebases']} "
                  f"lockstep_waits={s['lockstep_waits']} lockstep_timeouts={s['lockstep_timeouts']}")

    def write_logs(self) -> None:
        for tlog in self.tlogs.values():
            tlog.close()
        if self.log_dir is None:
            return
        m = self.server.metrics()
        m["timing"] = self.timing()
        m["timing"]["lockstep_timeout_sim_s"] = list(self.timeout_sim_s)
        (self.log_dir / "sitl_metrics.json").write_text(json.dumps(m, indent=1, default=_json))
        tr = self.server.truth
        if tr.path is not None and tr.path == self.log_dir / "truth.npz":
            tr.close()
        else:
            tr.write_npz(self.log_dir / "truth.npz")


def _json(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return str(o)


def run_blocking(runner: SitlRunner, out=None, early_stop: dict | None = None) -> int:
    """Run until SIGINT/SIGTERM; print the ready line, then counters on exit. Returns 0.
    ``early_stop["requested"]``: a signal already arrived during start-up."""
    out = out or sys.stdout

    runner.poller.wake_on_signals(lambda signum: runner.stop())

    def ready(line):
        print(line, file=out, flush=True)
        if early_stop and early_stop.get("requested"):
            runner.stop()
    runner.run(ready)
    runner.write_logs()
    t = runner.timing()
    print(f"plant-sitl stopped: sim={t['sim_s']:.3f}s wall={t['wall_s']:.3f}s "
          f"speed={t['speed_achieved']:.3f} cpu={100 * t['cpu_fraction_of_one_core']:.1f}% | "
          + runner.status_line(), file=out, flush=True)
    return 0
