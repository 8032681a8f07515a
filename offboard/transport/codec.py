"""Per-datagram MAVLink framing on pymavlink's generated codec (``parse_buffer``/``pack``).

Each datagram is parsed on its own (no parser state survives it), so a truncated frame can
never swallow the next datagram. Inside a datagram, frames are delimited by their length
field and decoded as pymavlink's ``MAVLink.decode`` does (CRC, signature, payload; MAVLink 2
frames by :class:`offboard.transport.fastframe.FrameDecoder`, which returns the same objects
with less work, and builds only the message ids in ``decode_ids`` when set); a candidate
that fails (bad CRC, bad length, cut off) costs one byte and the scan resumes on the next
byte, so a corrupted length cannot hide a valid frame that follows it.

Every byte of every datagram is accounted for in :class:`LinkCounters`:
``bytes == bytes_ok + bytes_rejected + bytes_discarded`` (rejected = well-formed frames of
unknown message ids); every datagram is either ``useful`` (at least one accepted frame) or
``useless``. Each rejected candidate frame is counted once by its reason.

Signing (MAVLink 2): :meth:`MavCodec.setup_signing` installs a 32-byte key; outgoing frames
are signed; incoming unsigned frames are rejected (counted as ``unsigned_rejected``) unless
their message id is in ``allow_unsigned_ids`` or ``require_signing`` is false.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass, field
from typing import Iterable, Optional

from pymavlink.dialects.v20 import common as mavlink2

from ..program import UsageError
from .fastframe import SKIPPED, UNKNOWN, FrameDecoder

# Message ids that PX4 accepts unsigned even when signing is required.
PX4_UNSIGNED_OK = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS,
                             mavlink2.MAVLINK_MSG_ID_ADSB_VEHICLE,
                             mavlink2.MAVLINK_MSG_ID_COLLISION})

# MAVLink signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC.
SIGNING_EPOCH_US = 1420070400 * 1_000_000   # 2015-01-01, MAVLink signing's epoch


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy and QGroundControl derive: SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


class SigningKeyError(UsageError, ValueError):
    """A signing key file that cannot be read (missing, unreadable, empty)."""


def read_signing_key_file(path) -> bytes:
    """A key file holds a passphrase (one line); its SHA-256 is the key.
    :class:`SigningKeyError` names the file and what is wrong with it."""
    try:
        with open(path, "r", encoding="utf-8") as f:
            text = f.read().strip()
    except (OSError, UnicodeDecodeError) as exc:
        why = os.strerror(exc.errno) if getattr(exc, "errno", None) else str(exc)
        raise SigningKeyError(f"signing key file {path}: {why} (create it with one line, the "
                              f"passphrase; see offboard setup-signing)") from None
    if not text:
        raise SigningKeyError(f"signing key file {path} is empty")
    return signing_key_from_passphrase(text)


@dataclass
class LinkCounters:
    datagrams: int = 0
    bytes: int = 0
    useful: int = 0           # datagrams with at least one accepted frame
    useless: int = 0          # datagrams with none
    frames_ok: int = 0
    bytes_ok: int = 0
    bad_crc: int = 0
    bad_length: int = 0
    bad_header: int = 0
    unknown_id: int = 0       # well-formed frames of a message id the dialect does not know
    bad_signature: int = 0
    unsigned_rejected: int = 0
    bytes_rejected: int = 0   # bytes of unknown-id frames (well-formed, not decodable here)
    truncated: int = 0        # datagrams whose last frame was cut off
    bytes_discarded: int = 0  # junk, truncated tails, bytes skipped to resynchronise
    sent_frames: int = 0
    sent_bytes: int = 0
    by_id: dict = field(default_factory=dict)
    # unsigned HEARTBEATs dropped because signing is required, per source system id: an
    # autopilot that does not sign is heard only here
    unsigned_heartbeats: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The flat counters (the per-id and per-system tallies are left out)."""
        d = asdict(self)
        d.pop("by_id")
        d.pop("unsigned_heartbeats")
        return d

    def summary(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.as_dict().items())


class MavCodec:
    """One MAVLink endpoint identity (system/component id, sequence, signing state).

    ``decode(datagram)`` returns the accepted messages; ``encode(msg)`` returns the bytes of
    one frame with this endpoint's next sequence number (and signature when signing).
    """

    def __init__(self, src_system: int, src_component: int, *, dialect=mavlink2):
        self.dialect = dialect
        self.mav = dialect.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.counters = LinkCounters()
        self.require_signing = False
        self._allow_unsigned: frozenset[int] = frozenset()
        self._fast = FrameDecoder(self.mav, dialect=dialect)

    @property
    def decode_ids(self) -> Optional[frozenset]:
        """Message ids that :meth:`decode` returns; frames of other ids are checked (CRC,
        signature) and counted as accepted but not built or returned. None: all."""
        return self._fast.decode_ids

    @decode_ids.setter
    def decode_ids(self, ids: Optional[Iterable[int]]) -> None:
        self._fast.decode_ids = None if ids is None else frozenset(ids)

    # ------------------------------------------------------------------ signing
    def setup_signing(self, key: bytes, *, now_us: int, sign_outgoing: bool = True,
                      require_signing: bool = True,
                      allow_unsigned_ids: Iterable[int] = PX4_UNSIGNED_OK, link_id: int = 0) -> None:
        """Install a 32-byte key. ``now_us`` (Unix epoch microseconds) seeds the timestamp."""
        if len(key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        s = self.mav.signing
        s.secret_key = bytes(key)
        s.sign_outgoing = sign_outgoing
        s.link_id = link_id
        s.timestamp = max(0, (int(now_us) - SIGNING_EPOCH_US) // 10)
        self.require_signing = require_signing
        self._allow_unsigned = frozenset(allow_unsigned_ids)
        s.allow_unsigned_callback = self._allow_unsigned_cb

    def clear_signing(self) -> None:
        """Signing off (PX4, on SETUP_SIGNING with an all-zero key): nothing signed or required."""
        s = self.mav.signing
        s.secret_key = None
        s.sign_outgoing = False
        self.require_signing = False

    def _allow_unsigned_cb(self, mav, msg_id: int) -> bool:
        return (not self.require_signing) or msg_id in self._allow_unsigned

    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    # ------------------------------------------------------------------ receive
    def decode(self, datagram: bytes) -> list:
        """The accepted messages of one datagram (every byte of it is accounted for)."""
        c = self.counters
        c.datagrams += 1
        n = len(datagram)
        c.bytes += n
        data = bytes(datagram)
        decode = self.mav.decode
        fast = self._fast.decode
        ids = self._fast.decode_ids
        ok0 = c.frames_ok
        by_id = c.by_id
        signing = self.mav.signing
        out = []
        i = 0
        cut = False
        while i < n:
            b = data[i]
            if b == 0xFD:
                if i + 3 > n:
                    ln = None
                else:
                    ln = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
            elif b == 0xFE:
                ln = 8 + data[i + 1] if i + 2 <= n else None
            else:
                c.bytes_discarded += 1          # junk between frames
                i += 1
                continue
            if ln is None or i + ln > n:
                if not cut:                     # a frame cut off by the end of the datagram
                    c.truncated += 1
                    cut = True
                c.bytes_discarded += 1
                i += 1
                continue
            stream = None
            if b == 0xFD and data[i + 2] & 0x01 and signing.secret_key is not None:
                stream = (data[i + ln - 13], data[i + 5], data[i + 6])   # (link_id, sysid, compid)
                ts_before = signing.stream_timestamps.get(stream)
            try:
                m = fast(data, i, ln) if b == 0xFD else decode(bytearray(data[i:i + ln]))
            except Exception as exc:            # pymavlink's MAVError (CRC, length, signature)
                if stream is not None:
                    self._restore_stream(stream, ts_before)
                self._reject(str(exc), data[i:i + ln])
                c.bytes_discarded += 1          # resynchronise on the next byte
                i += 1
                continue
            if m is UNKNOWN or (b != 0xFD and m.get_type().startswith("UNKNOWN_")):
                c.unknown_id += 1
                c.bytes_rejected += ln
            else:
                c.frames_ok += 1
                c.bytes_ok += ln
                if m is SKIPPED:                # valid, but not built (not in decode_ids)
                    mid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
                else:
                    mid = m.get_msgId()
                    # the fast decoder skips ids outside decode_ids; pymavlink builds every
                    # MAVLink 1 frame, so those are filtered here
                    if b == 0xFD or ids is None or mid in ids:
                        out.append(m)
                by_id[mid] = by_id.get(mid, 0) + 1
            i += ln
        if c.frames_ok != ok0:
            c.useful += 1
        else:
            c.useless += 1
        return out

    def _restore_stream(self, stream, ts_before) -> None:
        # pymavlink (2.4.50) records a stream's timestamp before it checks the signature, so
        # one forged frame with a far-future timestamp would make every genuine frame of that
        # stream "old" afterwards; a rejected frame must not move the stream's timestamp.
        st = self.mav.signing.stream_timestamps
        if ts_before is None:
            st.pop(stream, None)
        else:
            st[stream] = ts_before

    def _reject(self, reason: str, frame: bytes) -> None:
        c = self.counters
        if "CRC" in reason:
            c.bad_crc += 1
        elif "signature" in reason:
            if frame[0] == 0xFD and frame[2] & 0x01:
                c.bad_signature += 1
            else:
                c.unsigned_rejected += 1
                v2 = frame[0] == 0xFD
                if len(frame) >= (10 if v2 else 6):
                    msg_id = (frame[7] | frame[8] << 8 | frame[9] << 16) if v2 else frame[5]
                    if msg_id == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
                        sysid = frame[5] if v2 else frame[3]
                        hb = c.unsigned_heartbeats
                        hb[sysid] = hb.get(sysid, 0) + 1
        elif "length" in reason:
            c.bad_length += 1
        else:
            c.bad_header += 1

    # ------------------------------------------------------------------ send
    def encode(self, msg) -> bytes:
        """Pack ``msg`` (a pymavlink message object) as one frame from this endpoint."""
        mav = self.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        self.counters.sent_frames += 1
        self.counters.sent_bytes += len(buf)
        return bytes(buf)
