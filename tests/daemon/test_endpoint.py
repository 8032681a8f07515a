"""The datagram endpoint on its socket: every queued datagram is read, in order, in as few
wake-ups as it takes; a send the kernel cannot take now is queued and sent in order."""

from __future__ import annotations

import asyncio
import socket

from offboard.transport.endpoint import DatagramEndpoint, free_udp_ports


def _run(coro):
    return asyncio.run(asyncio.wait_for(coro, 20.0))


def test_queued_datagrams_are_all_read_in_order_and_peer_adopted():
    async def main():
        got = []
        ep = await DatagramEndpoint.open(("127.0.0.1", 0), lambda d, a, t: got.append((d, a, t)),
                                         lambda: 42.0)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.bind(("127.0.0.1", 0))
        try:
            for k in range(200):                # queued before the loop gets to read any
                tx.sendto(bytes([k % 256]) * (1 + k), ep.local)
            for _ in range(200):
                if len(got) == 200:
                    break
                await asyncio.sleep(0.01)
            assert [d for d, _, _ in got] == [bytes([k % 256]) * (1 + k) for k in range(200)]
            assert {a for _, a, _ in got} == {tx.getsockname()} and {t for *_, t in got} == {42.0}
            assert ep.received == 200 and 1 <= ep.wakeups < 200      # several per wake-up
            assert ep.remote == tx.getsockname()                       # adopted
            assert ep.sendto(b"back") and tx.recv(100) == b"back"
        finally:
            ep.close()
            tx.close()
        assert not ep.is_open and ep.sendto(b"x") is False
    _run(main())


class _Busy:
    """A socket whose first ``n`` sends find the buffer full (EAGAIN)."""

    def __init__(self, sock, n):
        self.sock, self.n = sock, n

    def sendto(self, data, dest):
        if self.n:
            self.n -= 1
            raise BlockingIOError
        return self.sock.sendto(data, dest)

    def __getattr__(self, name):
        return getattr(self.sock, name)


def test_sends_the_kernel_refuses_for_now_are_queued_and_sent_in_order():
    async def main():
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(5.0)
        ep = await DatagramEndpoint.open(("127.0.0.1", 0), lambda *a: None, lambda: 0.0,
                                         remote=rx.getsockname(), adopt_peer=False)
        real = ep._sock
        ep._sock = _Busy(real, 2)
        try:
            assert all(ep.sendto(bytes([k])) for k in range(5))     # 0 refused; 1..4 behind it
            assert ep.sent == 5 and len(ep._backlog) == 5
            for _ in range(100):
                if not ep._backlog:
                    break
                await asyncio.sleep(0.01)
            assert [rx.recv(10) for _ in range(5)] == [bytes([k]) for k in range(5)]
            assert ep.send_errors == 0
        finally:
            ep._sock = real
            ep.close()
            rx.close()
    _run(main())


def test_a_send_error_is_counted_not_raised():
    async def main():
        ep = await DatagramEndpoint.open(("127.0.0.1", 0), lambda *a: None, lambda: 0.0,
                                         remote=("127.0.0.1", 9), adopt_peer=False)
        try:
            assert ep.sendto(b"x" * 70000) is False        # larger than any UDP datagram
            assert ep.send_errors == 1 and isinstance(ep.last_error, OSError)
        finally:
            ep.close()
    _run(main())


def test_a_port_in_use_is_refused_naming_it_even_by_a_second_endpoint():
    """No SO_REUSEADDR: a second program on a port (a second plant-sitl --instance 5, a second
    offboard run) used to bind silently and take the first one's datagrams, and its vehicle."""
    import errno

    import pytest

    from offboard.program import UsageError
    from offboard.transport.endpoint import BindError

    async def main():
        first = await DatagramEndpoint.open(("127.0.0.1", 0), lambda d, a, t: None, lambda: 0.0)
        host, port = first.local
        plain = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for local in ((host, port), ("0.0.0.0", port)):        # the wildcard overlaps too
                with pytest.raises(BindError) as exc:
                    await DatagramEndpoint.open(local, lambda d, a, t: None, lambda: 0.0,
                                                in_use_hint="use another port")
                e = exc.value
                assert e.in_use and e.errno == errno.EADDRINUSE and e.port == port
                assert isinstance(e, UsageError) and isinstance(e, OSError)
                assert str(e) == (f"UDP port {local[0]}:{port} is in use by another program: "
                                  f"use another port")
            with pytest.raises(OSError):                           # nor can a plain socket
                plain.bind((host, port))
        finally:
            plain.close()
            first.close()
        again = await DatagramEndpoint.open((host, port), lambda d, a, t: None, lambda: 0.0)
        again.close()                                              # free once closed
    _run(main())


def test_free_udp_ports_are_distinct_and_free():
    ports = free_udp_ports(8)
    assert len(set(ports)) == 8
    socks = []
    try:
        for p in ports:                       # each can be bound, all at once
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", p))
    finally:
        for s in socks:
            s.close()
