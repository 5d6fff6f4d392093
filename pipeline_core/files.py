"""Writing files so that a reader never sees half of one: ``write_atomic`` and friends.

Every plugin that writes a file into a run folder (reports, models, plots, caches) uses these, so a
crash or Ctrl-C mid-write leaves the old file or none, never a truncated one.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .ending import make_temp


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``path`` via a temporary file in the same folder and ``os.replace``: never half-written; a
    temporary a SIGKILL left is removed later (:func:`atomic_output`)."""
    with atomic_output(path) as tmp, open(tmp, "wb" if isinstance(data, bytes) else "w") as fh:
        fh.write(data)


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """A temporary path next to ``path`` to write by any means (a library that wants a file name); it
    becomes ``path`` when the block ends without an error and is removed otherwise. Its name carries this
    process's pid: one a SIGKILL left is removed later (:mod:`.ending`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = make_temp(path)
    os.close(fd)
    try:
        yield Path(tmp)
        _ordinary_permissions(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json(path: Path, data: Any) -> None:
    """``data`` as indented JSON (a trailing newline), written atomically."""
    write_atomic(path, json.dumps(data, indent=2) + "\n")


def _ordinary_permissions(tmp: str) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions


__all__ = ["atomic_output", "write_atomic", "write_json"]
