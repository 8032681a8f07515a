"""The .tlog format: each record is an 8-byte big-endian timestamp (microseconds since the
Unix epoch) followed by one raw MAVLink packet. pymavlink's ``mavutil.mavlink_connection``,
``mavlogdump.py`` and MAVProxy read it.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO, Iterator

_TS = struct.Struct(">Q")


class TlogWriter:
    """Appends (timestamp, packet) records; flushes on every ``flush_every`` records."""

    def __init__(self, path: str | Path, flush_every: int = 64):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: BinaryIO | None = open(self.path, "wb")
        self.records = 0
        self._flush_every = max(1, flush_every)

    def write(self, t_us: int, packet: bytes) -> None:
        self.write_many(t_us, (packet,))

    def write_many(self, t_us: int, packets) -> None:
        """``write(t_us, p)`` for each packet in turn, in one file write."""
        f = self._f
        if f is None:
            raise ValueError(f"tlog {self.path} is closed")
        if not packets:
            return
        ts = _TS.pack(int(t_us) & 0xFFFFFFFFFFFFFFFF)
        n0 = self.records
        f.write(ts + ts.join(packets))
        self.records = n0 + len(packets)
        fe = self._flush_every
        if self.records // fe != n0 // fe:
            f.flush()

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            self._f.close()
            self._f = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def frame_len(buf, i: int) -> int | None:
    """Length of the MAVLink frame starting at buf[i] (from its length field, and for MAVLink
    2 its signed flag), or None if buf[i] is not a frame start or its header is cut off."""
    n = len(buf) - i
    if n < 2:
        return None
    if buf[i] == 0xFD:
        return (12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0)) if n >= 3 else None
    return 8 + buf[i + 1] if buf[i] == 0xFE else None


def read_tlog(path: str | Path) -> Iterator[tuple[int, bytes]]:
    """Yield (t_us, packet) records. Packets are delimited by their own MAVLink length field;
    a record that does not start with a MAVLink magic byte is resynchronised on the next
    8-byte timestamp that precedes a magic byte (what pymavlink does with noisy logs)."""
    data = Path(path).read_bytes()
    i = 0
    n = len(data)
    while i + 8 < n:
        t_us = _TS.unpack_from(data, i)[0]
        ln = frame_len(data, i + 8)
        if ln is None or i + 8 + ln > n:
            i += 1            # noise: slide forward until a plausible record
            continue
        yield t_us, data[i + 8:i + 8 + ln]
        i += 8 + ln
