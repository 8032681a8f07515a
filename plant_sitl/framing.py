"""A faster MAVLink 2 encoder for the SITL's telemetry (bytes only, no meaning).

Equivalent to :meth:`offboard.transport.codec.MavCodec.encode` (same bytes: pymavlink's field
order), without pymavlink's message objects: payloads are packed here, per message class,
and framed by the transport's :class:`offboard.transport.fastframe.FrameEncoder` (MAVLink 2
trailing-zero truncation, CRC-16/MCRF4XX with the message's CRC_EXTRA, the codec's sequence
number and counters). Signed links fall back to the codec (pymavlink signs the frame).
"""

from __future__ import annotations

import inspect

from pymavlink.dialects.v20 import common as mavlink2

from offboard.transport.fastframe import FrameEncoder


def _defaults(cls) -> tuple:
    """The defaults pymavlink's ``xxx_encode`` gives its trailing (extension) arguments."""
    enc = getattr(mavlink2.MAVLink, cls.msgname.lower() + "_encode", None)
    if enc is None:
        return ()
    params = list(inspect.signature(enc).parameters.values())[1:]
    return tuple(p.default for p in params if p.default is not inspect.Parameter.empty)


def _compile_values_packer(cls):
    """``f(values) -> payload``: the fields given in declaration order (pymavlink's
    ``xxx_encode`` argument order; trailing extension fields may be left out and take
    pymavlink's defaults), packed in wire order with the message's own struct, arrays
    flattened; generated once per message class, so no per-frame loop over the fields."""
    n = len(cls.fieldnames)
    defaults = _defaults(cls)
    idx = {name: i for i, name in enumerate(cls.fieldnames)}
    items = []
    for name, alen in zip(cls.ordered_fieldnames, cls.array_lengths):
        t = cls.fieldtypes[idx[name]]
        items.append(f"*v[{idx[name]}]" if alen and t != "char" else f"v[{idx[name]}]")
    ns = {"pack": cls.unpacker.pack, "defaults": defaults, "n": n}
    exec("def packer(v):\n"                                    # noqa: S102 (own text)
         "    if len(v) < n:\n"
         "        v = tuple(v) + defaults[len(defaults) - (n - len(v)):]\n"
         f"    return pack({', '.join(items)})\n", ns)
    return ns["packer"]


class FastEncoder:
    def __init__(self, codec):
        self.codec = codec
        self._frame = FrameEncoder(codec).frame
        self._plans: dict[type, tuple] = {}
        self._vplans: dict[type, tuple] = {}

    def _plan(self, cls):
        plan = self._plans.get(cls)
        if plan is None:
            chars = {f for f, t in zip(cls.fieldnames, cls.fieldtypes) if t == "char"}
            fields = tuple((name, 0 if name in chars else n)
                           for name, n in zip(cls.ordered_fieldnames, cls.array_lengths))
            plan = (cls.id, bytes((cls.crc_extra,)), cls.unpacker.pack, fields)
            self._plans[cls] = plan
        return plan

    def encode_values(self, cls, values) -> bytes:
        """Encode a message of class ``cls`` from its field values in declaration order (the
        order of pymavlink's ``xxx_encode`` arguments; omitted trailing extension fields take
        its defaults), without building a pymavlink message object."""
        codec = self.codec
        if codec.mav.signing.sign_outgoing:
            return codec.encode(cls(*values))
        plan = self._vplans.get(cls)
        if plan is None:
            packer = _compile_values_packer(cls)
            plan = self._vplans[cls] = (cls.id, bytes((cls.crc_extra,)), packer)
        msgid, extra, packer = plan
        return self._frame(msgid, extra, packer(values))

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
