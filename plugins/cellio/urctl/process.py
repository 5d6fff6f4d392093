"""The emulator in its own process, driven through its console (tests and benchmarks).

ur_rtde's constructors hold Python's GIL while they wait for the controller's replies, so the emulator
cannot share a process with the client: it always runs as ``pipeline serve ur-controller``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from typing import Any


def loopback_for(seed: int) -> str:
    """A loopback address 127.0.x.y (y in 2..254) derived from ``seed`` (a pid), for parallel runs."""
    n = seed % (250 * 200)
    return f"127.0.{10 + n // 250}.{2 + n % 250}"


class EmulatorProcess:
    def __init__(self, series: str = "e-series", host: str | None = None, netft: bool = False,
                 extra: list[str] | None = None, startup_timeout_s: float = 60.0):
        self.host = host or loopback_for(os.getpid() + int(time.monotonic() * 1000) % 997)
        cmd = [sys.executable, "-m", "earphone_plugins.cellio.urctl.serve", "--series", series, "--host", self.host,
               "--netft" if netft else "--no-netft", *(extra or [])]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, bufsize=1)
        self.info: dict[str, Any] = {}
        self._lock = threading.Lock()
        deadline = time.monotonic() + startup_timeout_s
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                err = self.proc.stderr.read() if self.proc.stderr else ""
                raise RuntimeError(f"ur-controller emulator exited before it was ready: {err[-2000:]}")
            if line.startswith("ready "):
                self.info = json.loads(line[6:])
                return
        self.kill()
        raise RuntimeError("ur-controller emulator not ready in time")

    def ask(self, line: str) -> dict[str, Any]:
        with self._lock:
            assert self.proc.stdin is not None and self.proc.stdout is not None
            self.proc.stdin.write(line + "\n")
            self.proc.stdin.flush()
            return json.loads(self.proc.stdout.readline())

    def fault(self, name: str, value: float | None = None) -> dict[str, Any]:
        return self.ask(f"fault {name}" + ("" if value is None else f" {value}"))

    def stats(self) -> dict[str, Any]:
        return self.ask("stats")

    def state(self) -> dict[str, Any]:
        return self.ask("state")

    def messages(self) -> list[str]:
        return self.ask("messages")["messages"]

    def kill(self) -> None:
        """The controller vanishes (a lost network, a power cut)."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.ask("quit")
                self.proc.wait(timeout=10)
            except (OSError, ValueError, subprocess.TimeoutExpired):
                self.kill()
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                f.close()

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
