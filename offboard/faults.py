"""Fault injection for a datagram link: a seedable sans-I/O fault model and a thin UDP proxy.

:class:`FaultModel` decides, for each datagram submitted at time ``now``, what arrives and
when: ``submit(datagram, now) -> [(deliver_time, datagram), ...]`` (empty when it is lost).
It owns a ``random.Random(seed)``, so the same seed and the same submissions give the same
schedule. In order:

* ``loss`` P: the datagram is dropped;
* ``corrupt`` P: one random bit of one random byte is flipped (the bytes always change);
* ``duplicate`` P: a second copy is delivered right after the first;
* ``delay`` S + ``jitter`` S: the datagram arrives ``delay + U(0, jitter)`` later, but never
  before a datagram submitted earlier (jitter alone keeps the order, as a FIFO link does);
* ``reorder`` P: the datagram is held ``reorder_s`` longer (default 20 ms) outside that FIFO
  rule, so datagrams submitted after it overtake it;
* ``cut``: while set (``cut_at`` time, or :meth:`FaultModel.cut_now`), everything is dropped.

:class:`UdpFaultProxy` is the only part that touches sockets: it listens on ``listen``
(127.0.0.1 by default), adopts the first client that sends to it, forwards that client's
datagrams to ``to`` through one fault model and the replies back through another (seed + 1),
scheduling each delivery on the event loop.
"""

from __future__ import annotations

import asyncio
import random
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Callable, Optional

from .transport.endpoint import Addr, DatagramEndpoint


@dataclass(frozen=True)
class FaultSpec:
    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    reorder_s: float = 0.02
    cut_at: Optional[float] = None     # seconds from the proxy's start; None = never

    def __post_init__(self):
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"fault {name}={v}: a probability is in 0..1")
        for name in ("delay", "jitter", "reorder_s"):
            v = getattr(self, name)
            if not 0.0 <= v <= 10.0:
                raise ValueError(f"fault {name}={v}: seconds in 0..10")
        if self.cut_at is not None and self.cut_at < 0:
            raise ValueError(f"fault cut_at={self.cut_at}: seconds >= 0")

    @classmethod
    def parse(cls, text: str) -> "FaultSpec":
        """``"loss=0.1,delay=0.02,jitter=0.005"`` -> FaultSpec (unknown names are an error)."""
        known = {f.name for f in fields(cls)}
        kw: dict = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            name, sep, value = part.partition("=")
            name = name.strip()
            if not sep or name not in known:
                raise ValueError(f"fault spec {part!r}: expected NAME=VALUE with NAME in {sorted(known)}")
            try:
                kw[name] = float(value)
            except ValueError:
                raise ValueError(f"fault spec {part!r}: {value!r} is not a number") from None
        return cls(**kw)

    def describe(self) -> str:
        d = {k: v for k, v in asdict(self).items() if v not in (0.0, None) and k != "reorder_s"}
        if self.reorder:
            d["reorder_s"] = self.reorder_s
        return ",".join(f"{k}={v:g}" for k, v in d.items()) or "none"


@dataclass
class FaultCounters:
    submitted: int = 0
    dropped: int = 0         # lost at random
    cut: int = 0             # dropped because the link was cut
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0
    scheduled: int = 0       # deliveries scheduled (submitted - dropped - cut + duplicated)


class FaultModel:
    """Seedable, sans-I/O: ``submit(datagram, now)`` returns the deliveries it schedules."""

    def __init__(self, seed: int = 0, **faults):
        """``faults``: the fields of :class:`FaultSpec` (loss=, delay=, ...)."""
        self.spec = FaultSpec(**faults)
        self.rng = random.Random(seed)
        self.counters = FaultCounters()
        self._fifo_t = float("-inf")      # latest in-order delivery time scheduled
        self._cut = False

    @classmethod
    def from_spec(cls, spec: FaultSpec, seed: int = 0) -> "FaultModel":
        m = cls(seed)
        m.spec = spec
        return m

    def cut_now(self, cut: bool = True) -> None:
        self._cut = cut

    def submit(self, datagram: bytes, now: float) -> list[tuple[float, bytes]]:
        s = self.spec
        c = self.counters
        rng = self.rng
        c.submitted += 1
        if self._cut or (s.cut_at is not None and now >= s.cut_at):
            c.cut += 1
            return []
        # draw every random number in a fixed order so that one knob does not shift another
        u_loss, u_corrupt, u_dup, u_reorder, u_jitter = (rng.random() for _ in range(5))
        pos = rng.randrange(max(1, len(datagram)))
        bit = rng.randrange(8)
        if u_loss < s.loss:
            c.dropped += 1
            return []
        data = bytes(datagram)
        if u_corrupt < s.corrupt and data:
            b = bytearray(data)
            b[pos] ^= 1 << bit
            data = bytes(b)
            c.corrupted += 1
        t = now + s.delay + u_jitter * s.jitter
        if u_reorder < s.reorder:
            t += s.reorder_s
            c.reordered += 1
        else:
            t = max(t, self._fifo_t)
            self._fifo_t = t
        out = [(t, data)]
        if u_dup < s.duplicate:
            out.append((t, data))
            c.duplicated += 1
        c.scheduled += len(out)
        return out


def schedule(model: FaultModel, sends: list[tuple[float, bytes]]) -> list[tuple[float, bytes]]:
    """All deliveries of a sequence of (send_time, datagram), in delivery order (stable)."""
    out = []
    for now, d in sends:
        out.extend(model.submit(d, now))
    return sorted(out, key=lambda td: td[0])


def parse_hostport(text: str, default_host: str = "127.0.0.1") -> Addr:
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = default_host, text
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: expected HOST:PORT") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"{text!r}: port out of range")
    return (host or default_host, p)


@dataclass
class ProxyStats:
    client: Optional[Addr] = None
    from_client: int = 0
    to_server: int = 0
    from_server: int = 0
    to_client: int = 0
    stray: int = 0              # datagrams from neither the client nor the server
    up: dict = field(default_factory=dict)
    down: dict = field(default_factory=dict)


class UdpFaultProxy:
    """client <-> [listen] proxy [ephemeral] <-> ``to``, with a fault model each way."""

    def __init__(self, listen: Addr, to: Addr, spec: FaultSpec = FaultSpec(), seed: int = 0,
                 clock_now: Optional[Callable[[], float]] = None):
        self.listen_addr = listen
        self.to = to
        self.spec = spec
        self.seed = seed
        self.up = FaultModel.from_spec(spec, seed)
        self.down = FaultModel.from_spec(spec, seed + 1)
        self._now = clock_now
        self._t0 = 0.0
        self.client: Optional[Addr] = None
        self.stats = ProxyStats()
        self._front: Optional[DatagramEndpoint] = None
        self._back: Optional[DatagramEndpoint] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None

    @property
    def local(self) -> Optional[Addr]:
        return self._front.local if self._front else None

    def now(self) -> float:
        """Seconds since :meth:`start` (the fault models' time base, e.g. for cut_at)."""
        return (self._now() if self._now else self._loop.time()) - self._t0

    async def start(self) -> "UdpFaultProxy":
        self._loop = asyncio.get_running_loop()
        now = self._now or self._loop.time
        self._t0 = now()
        self._front = await DatagramEndpoint.open(self.listen_addr, self._from_client, now,
                                                  remote=None, adopt_peer=False,
                                                  in_use_hint="give --listen another port")
        self._back = await DatagramEndpoint.open((self.listen_addr[0], 0), self._from_server, now,
                                                 remote=self.to, adopt_peer=False)
        return self

    def cut(self, cut: bool = True) -> None:
        """Cut (or restore) both directions at once."""
        self.up.cut_now(cut)
        self.down.cut_now(cut)

    def _from_client(self, data: bytes, addr: Addr, _t: float) -> None:
        if self.client is None:
            self.client = self.stats.client = addr
        if addr != self.client:
            self.stats.stray += 1
            return
        self.stats.from_client += 1
        self._forward(self.up, data, self._send_server)

    def _from_server(self, data: bytes, addr: Addr, _t: float) -> None:
        if addr != self.to:
            self.stats.stray += 1
            return
        self.stats.from_server += 1
        if self.client is None:          # nobody to reply to yet (as a UDP peer that was never heard)
            return
        self._forward(self.down, data, self._send_client)

    def _send_server(self, data: bytes) -> None:
        if self._back is not None and self._back.sendto(data, self.to):
            self.stats.to_server += 1

    def _send_client(self, data: bytes) -> None:
        if self._front is not None and self._front.sendto(data, self.client):
            self.stats.to_client += 1

    def _forward(self, model: FaultModel, data: bytes, send: Callable[[bytes], None]) -> None:
        now = self.now()
        for t, d in model.submit(data, now):
            dt = t - now
            if dt <= 0:
                send(d)
            else:
                self._loop.call_later(dt, send, d)     # a no-op once the proxy is closed

    def snapshot(self) -> ProxyStats:
        return replace(self.stats, up=asdict(self.up.counters), down=asdict(self.down.counters))

    def close(self) -> None:
        for ep in (self._front, self._back):
            if ep is not None:
                ep.close()
        self._front = self._back = None
