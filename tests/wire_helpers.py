"""Helpers of the tests on the wire (real sockets on 127.0.0.1)."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(cond: Callable[[], object], within_s: float, every_s: float = 0.01) -> bool:
    """Poll ``cond`` until it is true or ``within_s`` has passed; its last value, as a bool."""
    deadline = time.monotonic() + within_s
    while not cond() and time.monotonic() < deadline:
        time.sleep(every_s)
    return bool(cond())
