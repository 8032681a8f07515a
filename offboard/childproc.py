"""A helper program run as a child process: started with its output going to a log file,
waited for until it prints its ready line, stopped with SIGINT (then killed if it hangs).
``offboard demo`` runs the SITL and the fault-injection proxy this way."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


class ReadyProcess:
    name = "child"
    ready_prefix = ""

    def __init__(self, cmd: list[str], log_path: Path):
        self.cmd = cmd
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None
        self.ready_line: str | None = None
        self._log = None
        self._interrupted = False

    def start(self, timeout_s: float) -> str:
        """Start it and return its ready line; raise RuntimeError if it exits or is not
        ready within ``timeout_s``."""
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            text = self.log_path.read_text(errors="replace")
            for line in text.splitlines():
                if line.startswith(self.ready_prefix):
                    self.ready_line = line
                    return line
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.name} exited with {self.proc.returncode} before it was "
                                   f"ready:\n{text[-2000:]}")
            time.sleep(0.02)
        self.stop()
        raise RuntimeError(f"{self.name} was not ready within {timeout_s:g} s (see {self.log_path})")

    def interrupt(self) -> None:
        """SIGINT, once: the child then shuts down on its own (writing its logs)."""
        if self.proc is not None and self.proc.poll() is None and not self._interrupted:
            self.proc.send_signal(signal.SIGINT)
            self._interrupted = True

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """Interrupt (unless already done: a second SIGINT while it writes its logs would
        kill it), wait, kill after ``timeout_s``; returns the exit code."""
        if self.proc is None:
            return None
        if self._log.closed:
            return self.proc.returncode
        if self.proc.poll() is None:
            self.interrupt()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode
