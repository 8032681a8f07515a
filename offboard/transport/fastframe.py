"""Precompiled MAVLink 2 framing for the per-sample path: the same bytes and the same message
objects as pymavlink's generated codec, with less work per frame (bytes only, no meaning).

:class:`FrameDecoder` is ``MAVLink.decode`` for MAVLink 2 frames: the same checks in the same
order (length, unknown id, CRC-16/MCRF4XX with the message's CRC_EXTRA, then the signature
with pymavlink's own ``check_signature`` and the link's ``allow_unsigned_callback``, counting
in ``mav.signing`` as pymavlink does), the same errors (:class:`MAVError` with pymavlink's
texts) and the same message object (fields, header, ``_signed``, ``_link_id``, ``_msgbuf``,
``_payload``, ``_crc``), from a per-message plan computed once. With ``decode_ids`` it checks
the frames of every other message id just as fully (CRC and signature) but does not build a
pymavlink object for them (:data:`SKIPPED`): the caller counts them.

:class:`FrameEncoder` is ``msg.pack(mav)`` + the codec's bookkeeping around a payload packed
with the message's own ``struct`` (no pymavlink object; :class:`AttitudeTargetEncoder` for the
setpoint): pymavlink's field order, MAVLink 2 trailing-zero truncation, the CRC, the link's sequence number, and when the link
signs, pymavlink's signature (link id, 48-bit timestamp, first 6 bytes of SHA-256(key +
frame)) with its timestamp incremented per frame.

Both are tested byte for byte (signed and unsigned) against pymavlink
(``tests/daemon/test_fastframe.py``).
"""

from __future__ import annotations

import hashlib
import struct

# CRC-16/MCRF4XX (MAVLink's X.25) of ``data`` continuing from ``initial`` (default 0xFFFF):
# fastcrc is a dependency of the package, and pymavlink computes its CRC with it too
from fastcrc.crc16 import mcrf4xx as crc16
from pymavlink.dialects.v20 import common as mavlink2

MAVError = mavlink2.MAVError
SKIPPED = object()          # a valid frame of a message id the caller did not ask to build
UNKNOWN = object()          # a well-formed frame of a message id the dialect does not know

_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_SIG_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN
_BODY = struct.Struct("<BBBBBBHB")      # the header after its magic byte
_CRC = struct.Struct("<H")
_SIG_TS = struct.Struct("<BQ")


class _Plan:
    """How pymavlink's ``decode`` turns one message type's unpacked tuple into constructor
    arguments (its ``orders``/``lengths`` walk, arrays as lists, strings stripped of NULs),
    compiled once into one function ``args(t)``."""
    __slots__ = ("cls", "extra", "unpack", "size", "args")

    def __init__(self, cls):
        self.cls = cls
        self.extra = bytes((cls.crc_extra,))
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        lens, order = cls.lengths, cls.orders
        t0 = self.unpack(bytes(self.size))          # which items are bytes (char arrays)
        items = []
        for o in order:                             # pymavlink's (tip, L) walk, as it is
            tip, n = sum(lens[:o]), lens[o]
            if isinstance(t0[tip], bytes):
                items.append(f"t[{tip}].rstrip(NUL)")
            elif n == 1:
                items.append(f"t[{tip}]")
            else:
                items.append("[" + ", ".join(f"t[{tip + k}]" for k in range(n)) + "]")
        ns = {"NUL": b"\x00"}
        exec(f"def args(t):\n    return ({', '.join(items)},)\n", ns)     # noqa: S102 (own text)
        self.args = ns["args"]


class FrameDecoder:
    """``decode(data, i, ln)``: the MAVLink 2 frame ``data[i:i+ln]`` (magic 0xFD, ``ln`` from
    its own length field) as pymavlink's ``MAVLink.decode`` would return it, or
    :data:`UNKNOWN` / :data:`SKIPPED`; raises :class:`MAVError` where pymavlink does."""

    def __init__(self, mav, decode_ids=None, dialect=mavlink2):
        self.mav = mav
        self.map = dialect.mavlink_map
        self.decode_ids = None if decode_ids is None else frozenset(decode_ids)
        self._plans: dict[int, _Plan] = {}
        self.ignore_crc = bool(getattr(dialect, "MAVLINK_IGNORE_CRC", 0))

    def decode(self, data: bytes, i: int, ln: int):
        flags = data[i + 2]
        sig_len = _SIG_LEN if flags & _SIGNED else 0
        mlen = data[i + 1]                      # (ln = 12 + mlen [+ 13]: pymavlink's length check holds)
        msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        p = self._plans.get(msgid)
        if p is None:                           # the first frame of this id: its plan
            cls = self.map.get(msgid)
            if cls is None:
                return UNKNOWN
            p = self._plans[msgid] = _Plan(cls)
        end = i + ln - sig_len                  # one past the CRC
        crc = data[end - 2] | (data[end - 1] << 8)
        crc2 = crc16(p.extra, crc16(memoryview(data)[i + 1:end - 2]))
        if crc != crc2 and not self.ignore_crc:
            raise MAVError("invalid MAVLink CRC in msgID %u 0x%04x should be 0x%04x" % (msgid, crc, crc2))
        mav = self.mav
        sig_ok = False
        signing = mav.signing
        if sig_len:
            signing.sig_count += 1
        msgbuf = None
        if signing.secret_key is not None:      # pymavlink's acceptance, step by step
            if sig_len:
                msgbuf = bytearray(data[i:i + ln])
                sig_ok = mav.check_signature(msgbuf, data[i + 5], data[i + 6])
                if sig_ok:
                    signing.goodsig_count += 1
                else:
                    signing.badsig_count += 1
            # a frame unsigned or badly signed: the link's callback decides
            accept = sig_ok
            if not accept and signing.allow_unsigned_callback is not None:
                accept = signing.allow_unsigned_callback(mav, msgid)
                if accept:
                    signing.unsigned_count += 1
                else:
                    signing.reject_count += 1
            if not accept:
                raise MAVError("Invalid signature")
        ids = self.decode_ids
        if ids is not None and msgid not in ids:
            return SKIPPED
        payload = data[i + 10:end - 2]
        size = p.size
        if len(payload) != size:
            payload = (payload + bytes(size - len(payload))) if len(payload) < size else payload[:size]
        try:
            m = p.cls(*p.args(p.unpack(payload)))
        except Exception as exc:                # as pymavlink
            raise MAVError("Unable to instantiate MAVLink message of type %s : %s" % (p.cls, exc))
        if msgbuf is None:
            msgbuf = bytearray(data[i:i + ln])
        m._signed = sig_ok
        if sig_ok:
            m._link_id = msgbuf[-13]
        m._msgbuf = msgbuf
        m._payload = msgbuf[6:ln - (2 + sig_len)]      # (pymavlink's offset 6, kept)
        m._crc = crc
        m._header = mavlink2.MAVLink_header(msgid, flags, data[i + 3], mlen, data[i + 4],
                                            data[i + 5], data[i + 6])
        return m


class FrameEncoder:
    """Frames around packed payloads for the codec ``codec`` (its MAVLink instance's sequence
    number, system/component ids and signing state; its LinkCounters)."""

    def __init__(self, codec):
        self.codec = codec

    def frame(self, msgid: int, extra: bytes, payload: bytes) -> bytes:
        """One frame around a packed (untruncated) payload, as ``MAVLink_message._pack``."""
        codec = self.codec
        mav = codec.mav
        signing = mav.signing
        payload = payload.rstrip(b"\0") or payload[:1]      # MAVLink 2 drops trailing zeros
        sign = signing.sign_outgoing
        body = _BODY.pack(len(payload), _SIGNED if sign else 0, 0, mav.seq, mav.srcSystem,
                          mav.srcComponent, msgid & 0xFFFF, msgid >> 16) + payload
        # the CRC covers the header after the magic byte, the payload and CRC_EXTRA: one call
        buf = b"\xfd" + body + _CRC.pack(crc16(body + extra))
        if sign:
            buf += _SIG_TS.pack(signing.link_id, signing.timestamp)[:7]
            h = hashlib.sha256(signing.secret_key)
            h.update(buf)
            buf += h.digest()[:6]
            signing.timestamp += 1
        mav.seq = (mav.seq + 1) % 256
        c = codec.counters
        c.sent_frames += 1
        c.sent_bytes += len(buf)
        return buf


class AttitudeTargetEncoder:
    """SET_ATTITUDE_TARGET (82) frames straight from the setpoint's fields."""

    def __init__(self, codec, dialect=mavlink2):
        cls = dialect.MAVLink_set_attitude_target_message
        if tuple(cls.ordered_fieldnames[:9]) != ("time_boot_ms", "q", "body_roll_rate", "body_pitch_rate",
                                                 "body_yaw_rate", "thrust", "target_system",
                                                 "target_component", "type_mask"):
            raise RuntimeError("unexpected SET_ATTITUDE_TARGET layout in this pymavlink")
        self._enc = FrameEncoder(codec)
        self._extra = bytes((cls.crc_extra,))
        self._pack = cls.unpacker.pack
        self._tail = (0.0,) * (sum(max(1, n) for n in cls.array_lengths[9:]))   # extensions

    def encode(self, time_boot_ms: int, target_system: int, target_component: int, type_mask: int,
               q, body_roll_rate: float, body_pitch_rate: float, body_yaw_rate: float,
               thrust: float) -> bytes:
        payload = self._pack(time_boot_ms, q[0], q[1], q[2], q[3], body_roll_rate, body_pitch_rate,
                             body_yaw_rate, thrust, target_system, target_component, type_mask,
                             *self._tail)
        return self._enc.frame(82, self._extra, payload)
