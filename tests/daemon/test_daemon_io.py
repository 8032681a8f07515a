"""Connection URLs and the serial framer of the asyncio adapter."""


import pytest

from offboard.daemon_io import ConnectionUrl, StreamFramer, UrlError, parse_url
from offboard.transport.codec import MavCodec


@pytest.mark.parametrize("url,want", [
    ("udpin:127.0.0.1:14540", ConnectionUrl("udpin", "127.0.0.1", 14540)),
    ("udpin:0.0.0.0:14541", ConnectionUrl("udpin", "0.0.0.0", 14541)),
    ("udp:127.0.0.1:14540", ConnectionUrl("udpin", "127.0.0.1", 14540)),
    ("udpout:10.0.0.2:14580", ConnectionUrl("udpout", "10.0.0.2", 14580)),
    ("udpin://127.0.0.1:14540", ConnectionUrl("udpin", "127.0.0.1", 14540)),
    ("udpout://192.168.1.5:14550", ConnectionUrl("udpout", "192.168.1.5", 14550)),
    ("udp://:14540", ConnectionUrl("udpin", "0.0.0.0", 14540)),
    ("/dev/ttyACM0", ConnectionUrl("serial", device="/dev/ttyACM0")),
    ("/dev/ttyUSB0:921600", ConnectionUrl("serial", device="/dev/ttyUSB0", baud=921600)),
    ("serial:///dev/ttyAMA0:57600", ConnectionUrl("serial", device="/dev/ttyAMA0", baud=57600)),
])
def test_parse_url_forms(url, want):
    assert parse_url(url) == want


@pytest.mark.parametrize("url,match", [
    ("udpin://:14540", "needs a host"),
    ("tcp:127.0.0.1:5760", "unsupported scheme"),
    ("udpin:127.0.0.1", "missing :PORT"),
    ("udpin:127.0.0.1:70000", "out of range"),
    ("udpout::14540", "needs a host"),
    ("", "empty"),
    ("/dev/ttyS0:fast", "baud"),
])
def test_parse_url_refusals(url, match):
    with pytest.raises(UrlError, match=match):
        parse_url(url)


def test_stream_framer_cuts_frames_across_reads_and_keeps_junk_apart():
    src = MavCodec(1, 1)
    frames = [src.encode(src.mav.heartbeat_encode(2, 12, 1, 0, 3)) for _ in range(3)]
    stream = b"\x00junk" + frames[0] + frames[1] + frames[2]
    f = StreamFramer()
    out = []
    for i in range(0, len(stream), 7):           # arbitrary read sizes
        out += f.feed(stream[i:i + 7])
    assert b"".join(out) == stream
    assert [o for o in out if o[0] == 0xFD] == frames
    dst = MavCodec(1, 191)
    msgs = [m for o in out for m in dst.decode(o)]
    assert len(msgs) == 3 and dst.counters.bytes_discarded == 5


def test_pack_frames_keeps_the_order_and_fills_datagrams_up_to_the_limit():
    from offboard.daemon_io import UDP_PAYLOAD_MAX, pack_frames
    frames = [bytes([0xFD]) + bytes(n - 1) for n in (60, 280, 40, 1400, 100, 1500)]
    assert UDP_PAYLOAD_MAX == 1000                  # what PX4 on NuttX reads of a datagram
    groups = pack_frames(frames)
    assert [f for g in groups for f in g] == frames                 # nothing lost, in order
    assert all(sum(map(len, g)) <= UDP_PAYLOAD_MAX for g in groups if len(g) > 1)
    # 60 + 280 + 40 | 1400, over the limit, alone | 100 (+ 1500 would pass it) | 1500, alone
    assert [len(g) for g in groups] == [3, 1, 1, 1]
    assert pack_frames([]) == []


def test_run_core_sends_the_frames_of_one_input_in_one_datagram():
    # GIVEN a core that answers one datagram with two frames (a setpoint and a command, as a
    # retried arming goes out with the sample's setpoint) and then is done
    import asyncio
    import socket

    from offboard.daemon_io import run_core
    src = MavCodec(245, 191)
    out = [src.encode(src.mav.set_attitude_target_encode(1000, 1, 1, 0b111, (1.0, 0.0, 0.0, 0.0),
                                                         0.0, 0.0, 0.0, 0.5)),
           src.encode(src.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))]

    class Core:
        done, exit_code, setpoints_sent, trace_phase = False, 0, 0, 0

        def start(self, now):
            return []

        def next_deadline(self):
            return None

        def on_datagram(self, data, now):
            self.done, self.setpoints_sent = True, 1
            return list(out)

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    peer.settimeout(5.0)
    url = parse_url(f"udpout:127.0.0.1:{peer.getsockname()[1]}")
    got = []

    async def main():
        def ready(ep):
            # WHEN the autopilot's datagram arrives
            peer.sendto(MavCodec(1, 1).encode(MavCodec(1, 1).mav.heartbeat_encode(2, 12, 1, 0, 3)),
                        ep._sock.getsockname())
        code = await asyncio.wait_for(run_core(Core(), url, ready=ready, handle_signals=False), 10)
        got.append(peer.recv(4096))
        return code

    try:
        assert asyncio.run(main()) == 0
    finally:
        peer.close()
    # THEN both frames left in one datagram, the setpoint first: a lockstep simulator that
    # wakes on the setpoint reads the command in the same wait
    assert got == [out[0] + out[1]]
