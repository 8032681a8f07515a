"""A minimal synchronous event loop for a program that owns its loop (plant-sitl).

:class:`Poller` implements the four methods :class:`~offboard.transport.endpoint.DatagramEndpoint`
calls on its loop (``add_reader``, ``remove_reader``, ``add_writer``, ``remove_writer``,
plus ``is_closed``) over :mod:`selectors`, and :meth:`Poller.wait` blocks until a file
descriptor is ready or the timeout passes, running the callbacks of what is ready. A signal
handled with :meth:`Poller.wake_on_signals` ends a wait at once.

Why not asyncio: a program that wakes on a fixed grid (the SITL, 100 times a second) pays
for asyncio's machinery on every wake-up (a future, a timer handle, a task step and a
second pass of the loop with its own ``epoll_wait``). Measured on the project's 2-core VM
(cold caches, 10 ms sleeps): ``await asyncio.sleep`` costs 240-280 us of CPU per wake-up,
a bare ``select`` about 80-100 us.
"""

from __future__ import annotations

import selectors
import signal
import socket
from typing import Callable, Optional

_R, _W = selectors.EVENT_READ, selectors.EVENT_WRITE


class Poller:
    def __init__(self):
        self._sel = selectors.DefaultSelector()
        self._cbs: dict[int, list] = {}         # fd -> [reader, writer]
        self._closed = False
        self._wake_r: Optional[socket.socket] = None
        self._wake_w: Optional[socket.socket] = None
        self._old_wakeup_fd: Optional[int] = None

    # ------------------------------------------------------------------ the loop API used
    def add_reader(self, fd: int, cb: Callable[[], object]) -> None:
        self._set(fd, 0, cb)

    def remove_reader(self, fd: int) -> bool:
        return self._set(fd, 0, None)

    def add_writer(self, fd: int, cb: Callable[[], object]) -> None:
        self._set(fd, 1, cb)

    def remove_writer(self, fd: int) -> bool:
        return self._set(fd, 1, None)

    def is_closed(self) -> bool:
        return self._closed

    def _set(self, fd: int, slot: int, cb) -> bool:
        cbs = self._cbs.get(fd)
        if cbs is None:
            if cb is not None:
                self._cbs[fd] = [cb, None] if slot == 0 else [None, cb]
                self._sel.register(fd, _R if slot == 0 else _W)
            return False
        had = cbs[slot] is not None
        cbs[slot] = cb
        mask = (_R if cbs[0] is not None else 0) | (_W if cbs[1] is not None else 0)
        if mask:
            self._sel.modify(fd, mask)
        else:
            del self._cbs[fd]
            self._sel.unregister(fd)
        return had

    # ------------------------------------------------------------------ waiting
    def wait(self, timeout: Optional[float]) -> int:
        """Wait up to ``timeout`` seconds (None: until something is ready; 0: poll) and run
        the callbacks of what is ready; returns how many were run."""
        n = 0
        for key, events in self._sel.select(timeout):
            cbs = self._cbs.get(key.fd)
            if cbs is None:
                continue                            # removed by an earlier callback
            if events & _R and cbs[0] is not None:
                cbs[0]()
                n += 1
            if events & _W and cbs[1] is not None:
                cbs[1]()
                n += 1
        return n

    def wake_on_signals(self, handler: Callable[[int], None],
                        signals=(signal.SIGINT, signal.SIGTERM)) -> None:
        """Handle ``signals`` with ``handler(signum)`` (run by Python between bytecodes, in
        the main thread) and make them end a :meth:`wait` at once (``signal.set_wakeup_fd``:
        without it a wait would run to its timeout after the handler)."""
        r, w = socket.socketpair()
        r.setblocking(False)
        w.setblocking(False)
        self._wake_r, self._wake_w = r, w
        self._old_wakeup_fd = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
        self.add_reader(r.fileno(), self._drain_wakeups)
        for s in signals:
            signal.signal(s, lambda signum, frame: handler(signum))

    def _drain_wakeups(self) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._wake_r is not None:
            signal.set_wakeup_fd(self._old_wakeup_fd if self._old_wakeup_fd is not None else -1)
            self.remove_reader(self._wake_r.fileno())
            self._wake_r.close()
            self._wake_w.close()
        self._sel.close()
        self._cbs.clear()
