"""The runner's socket reading: free-running, the event loop does not wake it per datagram; it
reads what queued at each of its wake-ups (DatagramEndpoint.poll), before stepping."""
from __future__ import annotations

import asyncio
import socket

from offboard.transport.codec import MavCodec
from offboard.transport.endpoint import DatagramEndpoint, free_udp_port
from plant_sitl.runner import SitlRunner

from .harness import sitl_config


def test_endpoint_poll_reads_what_queued_in_order():
    async def main():
        got = []
        a = await DatagramEndpoint.open(("127.0.0.1", 0), lambda d, addr, t: got.append((d, addr)),
                                        lambda: 0.0, adopt_peer=True)
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        b.bind(("127.0.0.1", 0))
        try:
            await asyncio.sleep(0)                  # the transport starts reading
            a.pause_reading()
            for i in range(5):
                b.sendto(bytes([i]) * (i + 1), a.local)
            await asyncio.sleep(0.05)
            assert got == []                        # paused: the event loop did not read
            assert a.poll() == 5
            assert [d for d, _ in got] == [bytes([i]) * (i + 1) for i in range(5)]
            assert a.remote == b.getsockname() and a.received == 5   # peer adopted
            assert a.poll() == 0
            b.sendto(b"late", a.local)
            await asyncio.sleep(0.02)
            assert a.poll(limit=10) == 1 and got[-1][0] == b"late"
            a.resume_reading()
            b.sendto(b"loop", a.local)
            for _ in range(100):
                if got[-1][0] == b"loop":
                    break
                await asyncio.sleep(0.01)
            assert got[-1][0] == b"loop"            # the event loop reads again
        finally:
            a.close()
            b.close()
    asyncio.run(main())


def test_free_running_runner_polls_and_answers():
    ports = [free_udp_port() for _ in range(4)]
    cfg = sitl_config(f"sitl.offboard_local_port={ports[0]}", f"sitl.offboard_remote_port={ports[1]}",
                      f"sitl.gcs_local_port={ports[2]}", f"sitl.gcs_remote_port={ports[3]}",
                      "sitl.status_every_s=0")
    runner = SitlRunner(cfg, speed=4.0, log=lambda s: None)
    cli = MavCodec(245, 191)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", ports[1]))
    sock.setblocking(False)
    seen = {}

    async def client():
        while not runner.endpoints:
            await asyncio.sleep(0.01)
        reading = [ep.transport.is_reading() for ep in runner.endpoints.values()]
        for msg in (cli.mav.heartbeat_encode(18, 8, 0, 0, 0),
                    cli.mav.ping_encode(123, 7, 0, 0),
                    cli.mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)):
            sock.sendto(cli.encode(msg), ("127.0.0.1", ports[0]))
        for _ in range(300):
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                await asyncio.sleep(0.005)
                continue
            for m in cli.decode(data):
                if m.get_type() != "PING" or m.target_system == 245:   # not its own PING stream
                    seen.setdefault(m.get_type(), m)
            if {"PING", "COMMAND_ACK", "AUTOPILOT_VERSION"} <= set(seen):
                break
        runner.stop()
        return reading

    async def main():
        task = asyncio.create_task(client())
        await runner.run(until_sim_s=20.0)
        return await task

    try:
        reading = asyncio.run(main())
    finally:
        sock.close()
    assert reading == [False, False]            # free-running: the sockets are polled
    assert seen["PING"].seq == 7 and seen["PING"].target_system == 245
    assert seen["COMMAND_ACK"].command == 512 and seen["COMMAND_ACK"].result == 0
    assert seen["AUTOPILOT_VERSION"].capabilities
    assert runner.server.links["offboard"].codec.counters.frames_ok == 3
    assert runner.stats["wakeups"] > 0 and runner.server.t_s < 20.0
