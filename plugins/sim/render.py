"""Offscreen rendering of the simulated cell to PNG (EGL, then OSMesa); a notice, never a crash."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

_PROBE = """
import mujoco, sys
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
r = mujoco.Renderer(m, 8, 8)
r.update_scene(mujoco.MjData(m))
r.render()
"""


def _gl_backend() -> str | None:
    """Which MUJOCO_GL works here. Probed in a child process: a failing GL can abort the process."""
    if os.environ.get("MUJOCO_GL"):
        candidates = [os.environ["MUJOCO_GL"]]
    else:
        candidates = ["egl", "osmesa"]
    for gl in candidates:
        env = dict(os.environ, MUJOCO_GL=gl, PYOPENGL_PLATFORM=gl)
        try:
            r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60)
        except (OSError, subprocess.TimeoutExpired):
            continue
        if r.returncode == 0:
            return gl
    return None


def prepare_gl() -> str | None:
    """Pick a working offscreen GL and export MUJOCO_GL. Call before MuJoCo is first imported."""
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    gl = _gl_backend()
    if gl is not None and "mujoco" not in sys.modules:
        os.environ["MUJOCO_GL"] = gl
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)
    return gl


def render_png(world, path: Path, width: int = 800, height: int = 600) -> str:
    """Render ``world`` from its overview camera to ``path``; returns a one-line message."""
    gl = prepare_gl()
    if gl is None:
        return "render skipped: no offscreen OpenGL (tried MUJOCO_GL=egl and osmesa)"
    if os.environ.get("MUJOCO_GL") != gl:
        return "render skipped: MuJoCo was loaded before an offscreen GL was chosen (set MUJOCO_GL=egl)"
    try:
        import mujoco

        from pipeline_core.files import write_atomic

        with mujoco.Renderer(world.model, height, width) as r:
            r.update_scene(world.data, camera="overview")
            img = np.asarray(r.render())
        write_atomic(Path(path), _png_bytes(img))
    except Exception as exc:  # noqa: BLE001 - GL stacks fail in many ways; rendering is optional
        return f"render skipped: {type(exc).__name__}: {exc}"
    return f"rendered {path} ({gl})"


def _png_bytes(img: np.ndarray) -> bytes:
    """Encode an (h, w, 3) uint8 image as PNG with the standard library (zlib)."""
    import struct
    import zlib

    h, w = img.shape[:2]
    raw = b"".join(b"\0" + img[y].astype(np.uint8).tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
