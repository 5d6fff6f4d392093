"""Write a scan as an ASCII PLY point cloud (scanner frame, mm), atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline_core.engine import write_atomic
from pipeline_core.interfaces import ScanResult


def scan_to_ply(scan: ScanResult) -> bytes:
    """Binary little-endian PLY (double x, y, z); comments carry T_base_scanner (row-major, mm)."""
    P = np.ascontiguousarray(np.asarray(scan.points_scanner_mm, dtype="<f8"))
    T = np.asarray(scan.T_base_scanner, float).reshape(-1)
    head = ["ply", "format binary_little_endian 1.0", "comment frame: scanner {C}, units mm",
            "comment T_base_scanner " + " ".join(f"{v:.12g}" for v in T),
            f"comment resolution_x_mm {scan.resolution_x_mm} pitch_y_mm {scan.pitch_y_mm}",
            f"element vertex {len(P)}", "property double x", "property double y", "property double z", "end_header"]
    return ("\n".join(head) + "\n").encode("ascii") + P.tobytes()


def read_ply_T_base_scanner(path: Path) -> np.ndarray | None:
    """The T_base_scanner comment of a PLY written by :func:`scan_to_ply` (None if absent)."""
    with open(path, "rb") as fh:
        for raw in fh:
            line = raw.decode("ascii", errors="replace")
            if line.startswith("comment T_base_scanner "):
                return np.array([float(v) for v in line.split()[2:18]]).reshape(4, 4)
            if line.startswith("end_header"):
                return None
    return None


def write_scan_ply(path: Path, scan: ScanResult) -> None:
    write_atomic(Path(path), scan_to_ply(scan))
