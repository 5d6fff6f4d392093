"""A dead peer noticed within 0.5 s whatever the PC is doing.

The PC's heartbeat thread (:class:`~.link.PcHeartbeat`) talks to every peer every 0.1 s over connections of
its own: it writes ``pc_heartbeat`` to the PLCs and reads the robot side's control words. A request that
fails (refused, reset, no reply within ``timeout_s × (retries + 1)``) means the peer is dead; the thread hands
that to :class:`PeerWatch`, which makes the run end:

* while a stage runs (the PC scans, matches, post-processes), the stage's thread gets :class:`PeerLost`
  raised asynchronously at its next Python instruction (``PyThreadState_SetAsyncExc``), so it ends even
  inside a long computation that never calls the link; a computation inside one C call (a large
  Open3D registration) ends when that call returns;
* between stages, the next stage's start raises it (a ``pipeline_stage_start`` hook), and the link's own
  next request to the dead peer raises it at once instead of waiting out its timeouts.

``PeerLost`` is an ``InfrastructureError``: the engine ends the run with exit 3 and a report naming the peer
and its address. Only a running stage is interrupted, never the engine's own reporting or closing.
"""

from __future__ import annotations

import ctypes
import threading
import time

from pipeline_core.errors import InfrastructureError


class PeerLost(InfrastructureError):
    """A peer of the line stopped answering the PC's heartbeat. Raised asynchronously as a class (the
    interpreter instantiates it without arguments), so each fault gets a subclass holding its message."""

    message = "a peer of the line stopped answering"

    def __init__(self, *args: object):
        super().__init__(*(args or (type(self).message,)))


def _raise_in(thread_id: int, exc_type: type[BaseException] | None) -> bool:
    """Raise ``exc_type`` in thread ``thread_id`` at its next instruction (None: cancel a pending one)."""
    obj = ctypes.py_object(exc_type) if exc_type is not None else ctypes.c_void_p(0)
    return ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), obj) == 1


class PeerWatch:
    """The first dead peer of a link, and the stage thread to interrupt while a stage runs."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.fault: type[PeerLost] | None = None
        self.peer: str | None = None  # key (master, slave, robot) of the dead peer
        self.noticed_at: float | None = None  # time.monotonic() of the failed request's end
        self.interrupted = False
        self._stage_thread: int | None = None

    def dead(self, peer: str, message: str) -> None:
        """Called by the heartbeat thread: ``peer`` is dead. The first call wins."""
        with self._lock:
            if self.fault is not None:
                return
            self.fault = type("PeerLost", (PeerLost,), {"message": message})
            self.peer, self.noticed_at = peer, time.monotonic()
            if self._stage_thread is not None:
                self.interrupted = _raise_in(self._stage_thread, self.fault)

    def check(self, peer: str | None = None) -> None:
        """Raise the fault (if ``peer`` is given: only when that peer is the dead one)."""
        fault = self.fault
        if fault is not None and (peer is None or peer == self.peer):
            raise fault()

    def enter_stage(self) -> None:
        """A stage starts on this thread: raise a fault already noticed, else interrupt it on one."""
        with self._lock:
            self.check()
            self._stage_thread = threading.get_ident()

    def leave_stage(self) -> None:
        """The stage returned or raised: no interrupt from here on."""
        with self._lock:
            self._stage_thread = None
