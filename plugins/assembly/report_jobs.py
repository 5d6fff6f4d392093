"""The run's report for people, with its two halves side by side: a forked child draws the PNG plots
(matplotlib) while this process writes the Rerun recording; then report.html embeds the plots.

Same files, same content as drawing them one after the other; on a machine with two or more cores the wall
is the longer half, not the sum. Where ``fork`` is not available (or with one core) the plots are drawn here.
The child writes each PNG atomically and exits with ``os._exit`` (no atexit handlers, no flushing of this
process's buffers); a child that fails leaves nothing half-written and the plots are drawn here instead. The
child dies with this process (parent-death signal) and takes the default action on SIGTERM, SIGHUP and SIGINT;
this process kills it when the recording or the wait ends with an error or a signal.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path
from typing import Any

from pipeline_core.ending import HANDLED_SIGNALS, die_with_parent, end_child


def _fork_ok() -> bool:
    return hasattr(os, "fork") and (os.cpu_count() or 1) > 1 and sys.platform != "darwin"


def _draw_in_child(run) -> int | None:
    """Fork a child that draws and writes the plots; its pid (None: not forked)."""
    from .report import make_plots

    if not _fork_ok():
        return None
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getpid()
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        for sig in HANDLED_SIGNALS:  # not the run's handlers: a signal to the process group ends the child
            signal.signal(sig, signal.SIG_DFL)
        die_with_parent(parent)  # a killed run's child writes nothing more into its folder
        from pipeline_core.files import write_atomic

        images = make_plots(run)
        for name, data in images.items():
            write_atomic(Path(run.out_dir) / name, data)
        write_atomic(Path(run.out_dir) / ".plots", "\n".join(sorted(images)) + "\n")
        code = 0
    except BaseException:  # noqa: BLE001 - the child reports by its exit code; the parent redraws
        code = 1
    finally:
        os._exit(code)


def _collect(run, status: int | None) -> dict[str, bytes] | None:
    """The child's plots (written), or None: not forked (``status`` None) or the child failed (then
    ``write_report`` draws)."""
    listing = Path(run.out_dir) / ".plots"
    if status is not None:
        if os.waitstatus_to_exitcode(status) == 0 and listing.exists():
            names = [n for n in listing.read_text().splitlines() if n]
            listing.unlink()
            return {n: (Path(run.out_dir) / n).read_bytes() for n in names}
        listing.unlink(missing_ok=True)
    return None


def write_report_files(run, force_limit_n: float | None) -> dict[str, Any]:
    """run.rrd, the PNGs and report.html; what the report says about them (as ``write_report`` returns, with
    ``recording``)."""
    from .recording import write_recording
    from .report import write_report

    pid = _draw_in_child(run)
    try:
        recording = write_recording(run, force_limit_n)
        status = None if pid is None else os.waitpid(pid, 0)[1]
    except BaseException:  # a signal, an error: the child ends now, not after its plots
        if pid is not None:
            end_child(pid)
            (Path(run.out_dir) / ".plots").unlink(missing_ok=True)
        raise
    images = _collect(run, status)
    files = write_report(run, recording, images)
    return {**files, "recording": recording}
