"""The control script's RTDE watchdog, kept alive without wiping commands.

ur_rtde's ``kickWatchdog`` writes 0 into the command register (``input_int_register_0``), and the control
script reads that register once per controller cycle: a kick sent in the same cycle as a streaming command
(speedL, speedJ, servoL, forceMode, which ur_rtde never waits for) replaces it, so the script never sees the
command. Every command ur_rtde sends writes that register too, so it feeds the watchdog by itself.

So the watchdog (``rtde_set_watchdog(..., "stop")``: the program stops when the register is not written at
least ``min_hz`` times a second) is fed by the commands while the PC streams, and by this kicker only when
the PC sends nothing: between stages, while a line waits for its next brace, scans and matches. The kicker
kicks only

* when no command went out for ``idle_s`` (at least three controller cycles: the script has read the last
  one), under the same lock as every command (ur_rtde's interface is not safe for concurrent sends), and
* when the arm is not streaming motion (a speed with nonzero velocity, or servo mode): there a PC that
  stops sending must let the watchdog stop the arm, which a kicking thread would prevent. Force mode on its
  own is the controller holding a contact within the wrench and speed limits it was given (an operator
  holds it for seconds without sending): the kicker keeps it alive.
"""

from __future__ import annotations

import threading
import time
from typing import Any


class WatchdogKicker:
    def __init__(self, rtde_c: Any, lock: threading.RLock, min_hz: float, control_period_s: float):
        self.rtde_c = rtde_c
        self.lock = lock
        self.min_hz = min_hz
        self.idle_s = max(3 * control_period_s, 0.25 / min_hz)
        self.last_send = time.monotonic()
        self.streaming = False  # set by the robot: the arm moves under streamed commands
        self.kicks = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ur-watchdog-kicker", daemon=True)
        self._thread.start()

    def sent(self) -> None:
        """A command went out (call with the lock held, after the call)."""
        self.last_send = time.monotonic()

    def _run(self) -> None:
        period = 0.25 / self.min_hz
        while not self._stop.wait(period / 2):
            if self.streaming or time.monotonic() - self.last_send < self.idle_s:
                continue
            with self.lock:
                if self._stop.is_set() or self.streaming or time.monotonic() - self.last_send < self.idle_s:
                    continue
                try:
                    if self.rtde_c.kickWatchdog():
                        self.kicks += 1
                except RuntimeError as exc:
                    self.error = f"kickWatchdog raised {exc}"
                self.last_send = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
