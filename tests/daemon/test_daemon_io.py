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
