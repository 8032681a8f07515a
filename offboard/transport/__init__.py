"""Transport plumbing shared by the daemon and the SITL: it moves and frames bytes, it never
interprets them (no frames, thrust, setpoint or mode meaning lives here).

* :mod:`.codec`    - per-datagram MAVLink 2 framing on pymavlink's generated codec, with
                     named counters for everything that is dropped, and signing
* :mod:`.tlog`     - the .tlog format (8-byte big-endian microseconds + raw packet)
* :mod:`.endpoint` - the thin asyncio datagram adapter (the only code that touches sockets)
* :mod:`.clock`    - the injectable clock (monotonic, fake)
"""
