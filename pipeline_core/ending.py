"""How a run ends: the signals that stop it, the cause and exit code of each way it ends, and the files a
killed process leaves behind.

* :class:`Signals` turns SIGTERM, SIGHUP and SIGINT into :class:`RunInterrupted` in the main thread, once;
  while the run closes its backends (the PLC told) and writes report.json the engine *defers* them: they are
  recorded and the exit code says so, but nothing is cut short.
* :func:`ending_of` names the cause of an ending and its exit code (docs/troubleshooting.md, "Exit codes").
* Temporary files are named ``.<name>.<pid>.<random>.tmp`` (:func:`make_temp`): one that outlives its writer
  (SIGKILL) is removed by the next atomic write of the same file or the next run in that folder
  (:func:`remove_stale_temps`), as its pid is no longer alive.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

from .errors import EXIT_FAILED, EXIT_INFRA, EXIT_OK, PipelineError, SafetyStop, StageFailed

#: exit code of a run stopped by signal N: 128 + N (SIGHUP 129, SIGINT 130, SIGTERM 143), as a shell reports it
EXIT_SIGNAL_BASE = 128
HANDLED_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
#: frames of an unexpected exception's traceback kept in report.json (innermost last)
TRACEBACK_FRAMES = 12


class RunInterrupted(KeyboardInterrupt):
    """SIGTERM, SIGHUP or SIGINT received: the run stops where it is and ends with exit 128 + the signal
    number. A ``KeyboardInterrupt``, so library code treats it as it treats Ctrl-C."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        self.signame = signal.Signals(self.signum).name
        super().__init__(f"interrupted by {self.signame}")

    @property
    def exit_code(self) -> int:
        return EXIT_SIGNAL_BASE + self.signum


class Signals:
    """While entered (in the main thread; elsewhere it does nothing), SIGTERM, SIGHUP and SIGINT raise
    :class:`RunInterrupted` where the main thread is, once: after that, and while :meth:`defer` is in
    effect, a signal is only recorded in ``received``. A signal whose disposition is "ignored" when entered
    (``nohup``, a background job's SIGINT) stays ignored. The previous handlers come back on exit."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self._armed = True
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in HANDLED_SIGNALS:
                previous = signal.getsignal(sig)
                if previous is signal.SIG_IGN:
                    continue
                self._previous[sig] = previous
                signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.received.append(signum)
        if self._armed:
            self._armed = False
            raise RunInterrupted(signum)

    def defer(self) -> None:
        """From now on a signal is recorded, not raised."""
        self._armed = False

    def arm(self) -> None:
        """From now on the next signal raises :class:`RunInterrupted` (once)."""
        self._armed = True

    @property
    def first(self) -> int | None:
        return self.received[0] if self.received else None


def _where(exc: BaseException) -> list[str]:
    frames = traceback.extract_tb(exc.__traceback__)[-TRACEBACK_FRAMES:]
    return [f"{f.filename}:{f.lineno} in {f.name}" for f in frames]


def ending_of(error: BaseException | None, signum: int | None, code: int, during: str) -> dict[str, Any]:
    """report.json's ``ending``: ``cause`` (completed, failed, safety_stop, fault, signal, exception), the
    ``exit_code``, ``during`` (what the run was doing), and for a signal its name, for an error its text and,
    if unexpected, where it was raised (innermost frame last). A signal received at any moment before
    report.json is written decides the cause and the exit code (128 + N), whatever error it caused
    (an import it interrupted fails with an ImportError)."""
    out: dict[str, Any] = {"during": during}
    if signum is not None:
        out.update(cause="signal", signal=signal.Signals(signum).name, exit_code=EXIT_SIGNAL_BASE + signum)
    elif error is None:
        out.update(cause="completed" if code == 0 else "failed", exit_code=code)
    elif isinstance(error, StageFailed):
        out.update(cause="failed", exit_code=EXIT_FAILED)
    elif isinstance(error, SafetyStop):
        out.update(cause="safety_stop", exit_code=EXIT_FAILED)
    elif isinstance(error, PipelineError):
        out.update(cause="fault", exit_code=error.exit_code)
    elif isinstance(error, KeyboardInterrupt):  # raised by code, not by a signal this run handled
        out.update(cause="signal", signal="SIGINT", exit_code=EXIT_SIGNAL_BASE + signal.SIGINT)
    else:
        out.update(cause="exception", exit_code=EXIT_INFRA)
    if error is not None and not isinstance(error, RunInterrupted):
        out["error"] = f"{type(error).__name__}: {error}"
        if not isinstance(error, PipelineError):
            out["traceback"] = _where(error)
    return out


def describe(ending: dict[str, Any]) -> str | None:
    """The report's ``failure`` for an ending that is not the run's own outcome: a signal or an exception."""
    if ending["cause"] == "signal":
        text = f"interrupted by {ending['signal']} during {ending['during']}"
        return f"{text} ({ending['error']})" if "error" in ending else text
    if ending["cause"] == "exception":
        where = f" at {ending['traceback'][-1]}" if ending.get("traceback") else ""
        return f"unexpected {ending['error']}{where} during {ending['during']} (traceback in report.json)"
    return None


def run_end_hooks(report: dict[str, Any], signals: Signals, call: Callable[[], None]) -> dict[str, Any]:
    """Run the run-end hooks (``call``: reports for people, the live page) with signals armed: a signal, the
    run's first or a second one, cuts them short; an error in them ends the run as that error would (the
    run's own outcome stays in ``success`` and in ``ending.outcome``). Signals are deferred afterwards, until
    report.json is written."""
    signals.arm()
    cut: BaseException | None = None
    try:
        call()
    except (Exception, KeyboardInterrupt) as exc:  # noqa: BLE001 - report.json is written whatever a hook raises
        cut = exc
    signals.defer()
    prior = report["ending"]
    if cut is not None:
        prior["run_end_hooks"] = f"cut short by {type(cut).__name__}: {cut}"
    if prior["exit_code"] in (EXIT_OK, EXIT_FAILED) and (cut is not None or signals.first is not None):
        ending = ending_of(cut, signals.first, EXIT_INFRA, "the run-end hooks (report files)")
        report["ending"] = {**ending, "outcome": prior["cause"], "run_end_hooks": prior.get("run_end_hooks")}
        report["failure"] = "; ".join(t for t in (report["failure"], describe(ending)) if t) or None
    return report


# --------------------------------------------------------------------------- temporary files

_TEMP = re.compile(r"^\..+\.(\d+)\.[^.]+\.tmp$")


def make_temp(path: Path) -> tuple[int, str]:
    """A temporary file beside ``path`` named ``.<name>.<pid>.<random>.tmp`` (``mkstemp``: fd and name).
    Stale temps of the same file left by a dead writer are removed first."""
    remove_stale_temps(path.parent, f".{path.name}.")
    return tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process: alive
    return True


def remove_stale_temps(folder: Path, prefix: str = ".") -> list[str]:
    """Remove ``folder``'s temporary files (:func:`make_temp`'s names starting with ``prefix``) whose writer's
    pid is not alive; their names. A reused pid keeps its file until a later clean."""
    removed = []
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        for entry in os.scandir(folder):
            m = _TEMP.match(entry.name)
            if m and entry.name.startswith(prefix) and not _alive(int(m.group(1))):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(entry.path)
                    removed.append(entry.name)
    return removed


# --------------------------------------------------------------------------- child processes

#: how often a child without Linux's parent-death signal looks for its parent
PARENT_POLL_S = 0.5


def die_with_parent(parent_pid: int) -> None:
    """In a child process: end when ``parent_pid`` ends, even by SIGKILL.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; everywhere: a daemon thread that polls
    ``os.getppid()`` and exits the process once it no longer is ``parent_pid``."""
    import time

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def end_child(pid: int) -> None:
    """SIGKILL child ``pid`` (if it still runs) and reap it."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(ChildProcessError):
        os.waitpid(pid, 0)
