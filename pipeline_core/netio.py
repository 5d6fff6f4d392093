"""Socket reads bounded by one deadline for a whole request (headers and body), not per ``recv``: a peer
that sends one byte just before each per-read timeout would otherwise hold a reader forever."""

from __future__ import annotations

import io
import socket
import time
from typing import Any


class DeadlineReader(io.RawIOBase):
    """Reads of ``sock`` that all end by ``deadline`` (``time.monotonic()`` s); TimeoutError after it."""

    def __init__(self, sock: socket.socket, deadline: float):
        super().__init__()
        self.sock, self.deadline = sock, deadline

    def readable(self) -> bool:
        return True

    def readinto(self, buf: Any) -> int:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("not complete within its deadline")
        self.sock.settimeout(left)
        return self.sock.recv_into(buf)


def deadline_file(sock: socket.socket, deadline: float) -> io.BufferedReader:
    """A buffered binary reader of ``sock`` (as ``sock.makefile("rb")``) whose reads end by ``deadline``."""
    return io.BufferedReader(DeadlineReader(sock, deadline))
