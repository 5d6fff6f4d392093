"""`pipeline run` in a process of its own, stopped from outside at a known moment: the child prints a marker
line on stderr at each hook (a plugin registered by the launcher) and raises an error on request
(``ENDINGS_RAISE=hook:stage:kind``); the test sends a real signal when the marker appears."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the CLI with a marker plugin (tests/endings_helpers.py's Marks) registered next to the installed ones
_LAUNCHER = """
import os, runpy, sys
import numpy as np
from pipeline_core import hookimpl
import pipeline_core.engine as E
import pipeline_core.plugins as P

def mark(text):
    print("@" + text, file=sys.stderr, flush=True)

RAISE = os.environ.get("ENDINGS_RAISE", "::").split(":")

def maybe_raise(hook, stage):
    if RAISE[0] == hook and RAISE[1] == stage:
        if RAISE[2] == "memory":
            np.empty(1 << 45)  # 256 TiB: numpy refuses it with a MemoryError ("Unable to allocate")
        raise RuntimeError(f"injected at {hook} of {stage}")

class Marks:
    @hookimpl
    def pipeline_run_start(self, context):
        mark("run_start")
    @hookimpl
    def pipeline_stage_start(self, stage, context):
        mark(f"stage_start {stage.instance_name} {context.cycle_index}")
        maybe_raise("stage_start", stage.instance_name)
    @hookimpl
    def pipeline_stage_end(self, stage, context, wall_s):
        maybe_raise("stage_end", stage.instance_name)
    @hookimpl(tryfirst=True)
    def pipeline_run_end(self, context, report):
        mark("run_end")
        maybe_raise("run_end", "")

build = E.Engine.build_backends
def build_backends(self, stack):
    mark("build_backends")
    return build(self, stack)
E.Engine.build_backends = build_backends
import pipeline_core.recipe as R
load = R.load_recipe
def load_recipe(*args, **kwargs):
    mark("load_recipe")
    if os.environ.get("ENDINGS_SLOW_LOAD"):
        import time
        time.sleep(2.0)  # a slow plugin import or recipe file: the moment a test signals
    return load(*args, **kwargs)
R.load_recipe = load_recipe
P._cached = P.load_plugins(extra=[("marks", Marks())])
mark("cli")
sys.argv = ["pipeline", *sys.argv[1:]]
runpy.run_module("pipeline_core.cli", run_name="__main__", alter_sys=True)
"""


@dataclass
class Ended:
    returncode: int
    #: seconds from the signal (or from the start, without one) to the process's exit
    after_s: float
    stderr: str
    stdout: str


class Run:
    """``pipeline run ARGS`` as a process group of its own (SIGINT at its default action, as a terminal
    would start it), its stderr read by a thread."""

    def __init__(self, *args: str, env: dict[str, str] | None = None):
        self.proc = subprocess.Popen([sys.executable, "-c", _LAUNCHER, "run", *args], cwd=ROOT, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                                     env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})},
                                     preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self.lines: list[str] = []
        self._q: queue.Queue[str] = queue.Queue()
        self._out: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=lambda: self._out.extend(self.proc.stdout or []), daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stderr or []:
            self.lines.append(line)
            self._q.put(line)

    def wait_for(self, marker: str, timeout_s: float = 120.0) -> None:
        """Until stderr has the line ``@marker``; fails if the run ends or the time runs out first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self._q.get(timeout=0.05)
            except queue.Empty:
                if self.proc.poll() is not None and self._q.empty():
                    break
                continue
            if line.strip() == f"@{marker}":
                return
        self.kill()
        raise AssertionError(f"no @{marker} from the run; its stderr:\n{''.join(self.lines)[-3000:]}")

    def send(self, sig: int, timeout_s: float = 20.0) -> Ended:
        self.proc.send_signal(sig)
        return self.wait(timeout_s)

    def wait(self, timeout_s: float = 120.0) -> Ended:
        t0 = time.monotonic()
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"the run did not end within {timeout_s} s:\n{''.join(self.lines)[-3000:]}") from None
        after = time.monotonic() - t0
        time.sleep(0.05)  # the reader threads reach the end of the pipes
        return Ended(self.proc.returncode, after, "".join(self.lines), "".join(self._out))

    def group_alive(self) -> bool:
        """Is any process of the run's group (its forked children) still there?"""
        try:
            os.killpg(self.proc.pid, 0)
        except ProcessLookupError:
            return False
        return True

    def others(self) -> list[int]:
        """The pids of the run's group other than the run itself (Linux /proc): its forked children."""
        pids = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            pid = int(stat.parent.name)
            if int(fields[2]) == self.proc.pid and pid != self.proc.pid and fields[0] != "Z":
                pids.append(pid)
        return pids

    def kill(self) -> None:
        if self.group_alive():
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)


def temp_files(folder: Path) -> list[str]:
    """Temporary files an atomic write leaves when killed (``.NAME.PID.RANDOM.tmp``)."""
    return sorted(p.name for p in Path(folder).glob(".*.tmp"))
