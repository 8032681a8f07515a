"""A faster MAVLink 2 frame encoder for the SITL's telemetry (bytes only, no meaning).

Equivalent to :meth:`offboard.transport.codec.MavCodec.encode` (same bytes: pymavlink's field
order, MAVLink 2 trailing-zero truncation, CRC-16/MCRF4XX with the message's CRC_EXTRA, the
codec's sequence number and counters), without pymavlink's per-frame header objects and CRC
accumulator. Signed links fall back to the codec (pymavlink signs the frame).
"""

from __future__ import annotations

import struct

try:                                    # pymavlink uses the same library when it is installed
    from fastcrc.crc16 import mcrf4xx as _crc16
except ImportError:                     # pragma: no cover - depends on the environment
    _crc16 = None
from pymavlink.generator.mavcrc import x25crc

_HDR = struct.Struct("<BBBBBBBHB")


def _crc(data: bytes) -> int:
    if _crc16 is not None:
        return _crc16(data)
    return x25crc(data).crc


class FastEncoder:
    def __init__(self, codec):
        self.codec = codec
        self._plans: dict[type, tuple] = {}

    def _plan(self, cls):
        plan = self._plans.get(cls)
        if plan is None:
            chars = {f for f, t in zip(cls.fieldnames, cls.fieldtypes) if t == "char"}
            fields = tuple((name, 0 if name in chars else n)
                           for name, n in zip(cls.ordered_fieldnames, cls.array_lengths))
            plan = (cls.id, bytes((cls.crc_extra,)), cls.unpacker.pack, fields)
            self._plans[cls] = plan
        return plan

    def _plan_values(self, cls):
        key = (cls, "values")
        plan = self._plans.get(key)
        if plan is None:
            chars = {f for f, t in zip(cls.fieldnames, cls.fieldtypes) if t == "char"}
            idx = {name: i for i, name in enumerate(cls.fieldnames)}
            order = tuple((idx[name], 0 if name in chars else n)
                          for name, n in zip(cls.ordered_fieldnames, cls.array_lengths))
            plan = (cls.id, bytes((cls.crc_extra,)), cls.unpacker.pack, order)
            self._plans[key] = plan
        return plan

    def encode_values(self, cls, values) -> bytes:
        """Encode a message of class ``cls`` from its field values in declaration order (the
        order of pymavlink's ``xxx_encode`` arguments, every field given), without building a
        pymavlink message object."""
        codec = self.codec
        if codec.mav.signing.sign_outgoing:
            return codec.encode(cls(*values))
        msgid, extra, pack, order = self._plan_values(cls)
        vals = []
        for i, n in order:
            v = values[i]
            if n:
                vals.extend(v)
            else:
                vals.append(v)
        return self._frame(msgid, extra, pack(*vals))

    def _frame(self, msgid, extra, payload) -> bytes:
        codec = self.codec
        mav = codec.mav
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        body = _HDR.pack(253, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                         msgid & 0xFFFF, msgid >> 16)[1:] + payload[:plen]
        frame = b"\xfd" + body + struct.pack("<H", _crc(body + extra))
        mav.seq = (mav.seq + 1) % 256
        c = codec.counters
        c.sent_frames += 1
        c.sent_bytes += len(frame)
        return frame

    def encode(self, msg) -> bytes:
        codec = self.codec
        mav = codec.mav
        if mav.signing.sign_outgoing:
            return codec.encode(msg)
        msgid, extra, pack, fields = self._plan(type(msg))
        vals = []
        for name, n in fields:
            v = getattr(msg, name)
            if n:
                vals.extend(v)
            elif v.__class__ is str:
                vals.append(v.encode())
            else:
                vals.append(v)
        return self._frame(msgid, extra, pack(*vals))
