"""The I/O helpers the SITL runner batches with: DatagramEndpoint.sendto_many, paused reading
with read_now, TlogWriter.write_many (each the same as its one-at-a-time form)."""
import asyncio
import socket

from offboard.transport.codec import MavCodec
from offboard.transport.endpoint import DatagramEndpoint
from offboard.transport.tlog import TlogWriter, read_tlog


def _rx_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def test_sendto_many_sends_one_datagram_each_in_order():
    async def main():
        rx = _rx_socket()
        got = []
        ep = await DatagramEndpoint.open(("127.0.0.1", 0), lambda d, a, t: got.append(d),
                                         lambda: 0.0, remote=rx.getsockname())
        try:
            frames = [bytes([i]) * (i + 1) for i in range(50)]
            assert ep.sendto_many(frames) == 50 and ep.sent == 50
            assert [rx.recv(1000) for _ in frames] == frames
            nowhere = await DatagramEndpoint.open(("127.0.0.1", 0), lambda d, a, t: None, lambda: 0.0)
            assert nowhere.sendto_many(frames[:3]) == 0 and nowhere.sent == 0
            nowhere.close()
        finally:
            ep.close()
            rx.close()
    asyncio.run(main())


def test_paused_reading_queues_and_read_now_hands_over_in_order():
    async def main():
        got = []
        ep = await DatagramEndpoint.open(("127.0.0.1", 0), lambda d, a, t: got.append(d), lambda: 0.0)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            ep.pause_reading()
            for i in range(200):                       # more than one reader round (64)
                tx.sendto(b"%d" % i, ep.local)
            await asyncio.sleep(0.05)
            assert got == []                           # nothing handed over while paused
            ep.read_now()
            assert got == [b"%d" % i for i in range(200)] and ep.received == 200
            ep.resume_reading()
            tx.sendto(b"after", ep.local)
            for _ in range(100):
                if len(got) == 201:
                    break
                await asyncio.sleep(0.01)
            assert got[-1] == b"after"                 # the reader hands over again
        finally:
            tx.close()
            ep.close()
    asyncio.run(main())


def test_tlog_write_many_equals_writes(tmp_path):
    codec = MavCodec(1, 1)
    pk = [codec.encode(codec.mav.heartbeat_encode(2, 12, i, 0, 3, 3)) for i in range(3)]
    a = TlogWriter(tmp_path / "a.tlog", flush_every=2)
    for p in pk * 3:
        a.write(1_700_000_000_123_456, p)
    a.close()
    b = TlogWriter(tmp_path / "b.tlog", flush_every=2)
    for _ in range(3):
        b.write_many(1_700_000_000_123_456, pk)
    assert b.records == 9
    b.close()
    assert (tmp_path / "a.tlog").read_bytes() == (tmp_path / "b.tlog").read_bytes()
    assert [p for _, p in read_tlog(tmp_path / "b.tlog")] == pk * 3


# ---------------------------------------------------------------- the SITL's own loop
def test_endpoint_on_poller_hands_over_datagrams_and_sends():
    from offboard.transport.poller import Poller
    poller = Poller()
    got = []
    rx = _rx_socket()
    ep = DatagramEndpoint.bind(("127.0.0.1", 0), lambda d, a, t: got.append(d), lambda: 0.0,
                               remote=rx.getsockname(), adopt_peer=False, loop=poller)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(b"one", ep.local)
        tx.sendto(b"two", ep.local)
        for _ in range(50):
            if len(got) == 2:
                break
            poller.wait(0.1)
        assert got == [b"one", b"two"]
        ep.pause_reading()
        tx.sendto(b"three", ep.local)
        assert poller.wait(0.05) == 0 and got == [b"one", b"two"]   # paused: left queued
        ep.read_now()
        assert got[-1] == b"three"
        assert ep.sendto(b"out") and rx.recv(100) == b"out"
    finally:
        tx.close()
        rx.close()
        ep.close()
        poller.close()


def test_poller_readers_and_writers_on_one_fd():
    from offboard.transport.poller import Poller
    poller = Poller()
    a, b = socket.socketpair()
    calls = []
    try:
        poller.add_writer(a.fileno(), lambda: calls.append("w"))
        assert poller.wait(0) == 1 and calls == ["w"]          # a socket is writable
        poller.add_reader(a.fileno(), lambda: (calls.append("r"), a.recv(10)))
        b.send(b"x")
        assert poller.wait(1.0) == 2 and calls[1:] == ["r", "w"]
        assert poller.remove_writer(a.fileno()) is True
        assert poller.remove_writer(a.fileno()) is False
        assert poller.wait(0) == 0                              # nothing to read, no writer
        poller.remove_reader(a.fileno())
        b.send(b"y")
        assert poller.wait(0.05) == 0 and calls == ["w", "r", "w"]
    finally:
        a.close()
        b.close()
        poller.close()
    assert poller.is_closed()


def test_signal_ends_a_poller_wait_at_once():
    import os
    import signal
    import threading
    import time
    from offboard.transport.poller import Poller
    old = signal.getsignal(signal.SIGUSR1)
    poller = Poller()
    seen = []
    try:
        poller.wake_on_signals(seen.append, signals=(signal.SIGUSR1,))
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGUSR1)).start()
        t0 = time.monotonic()
        while not seen and time.monotonic() - t0 < 5.0:
            poller.wait(2.0)
        took = time.monotonic() - t0
        assert seen == [signal.SIGUSR1]
        assert took < 1.0, took                 # not the 2 s timeout: the wake-up fd ended it
    finally:
        poller.close()
        signal.signal(signal.SIGUSR1, old)


def test_a_second_sitl_on_the_same_ports_is_refused_and_writes_nothing(tmp_path):
    """Two SITLs on one port used to share it (SO_REUSEADDR): the second printed "ready" on
    the first one's ports. Now its bind is refused before it writes any log."""
    import pytest

    from offboard.config import load_config
    from offboard.transport.endpoint import BindError, free_udp_ports
    from plant_sitl.runner import SitlRunner
    from tests.conftest import CONFIGS
    ports = free_udp_ports(4)
    cfg = load_config(CONFIGS / "sitl.yaml", [
        f"sitl.offboard_local_port={ports[0]}", f"sitl.offboard_remote_port={ports[1]}",
        f"sitl.gcs_local_port={ports[2]}", f"sitl.gcs_remote_port={ports[3]}"])
    first = SitlRunner(cfg, log_dir=tmp_path / "first")
    first.open()
    try:
        second = SitlRunner(cfg, log_dir=tmp_path / "second")
        with pytest.raises(BindError) as exc:
            second.open()
        assert exc.value.port == ports[0] and "--instance N" in str(exc.value)
        assert not second.endpoints and not (tmp_path / "second").exists()
        # the GCS port alone in use: the offboard port bound first is let go again
        first.endpoints["offboard"].close()
        third = SitlRunner(cfg, log_dir=tmp_path / "third")
        with pytest.raises(BindError) as exc:
            third.open()
        assert exc.value.port == ports[2] and "sitl.gcs_local_port" in str(exc.value)
        assert not third.endpoints and not (tmp_path / "third").exists()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", ports[0]))
        s.close()
    finally:
        for ep in first.endpoints.values():
            ep.close()
        first.poller.close()
        for tlog in first.tlogs.values():
            tlog.close()
