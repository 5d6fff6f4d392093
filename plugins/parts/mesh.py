"""The triangle mesh in millimetres, the value type every part, scene and model file becomes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TriMesh:
    """A triangle mesh in millimetres: ``vertices_mm`` (N, 3), ``faces`` (M, 3) int."""

    vertices_mm: np.ndarray
    faces: np.ndarray

    def transformed(self, T: np.ndarray) -> TriMesh:
        v = self.vertices_mm @ T[:3, :3].T + T[:3, 3]
        return TriMesh(v, self.faces.copy())

    def concat(self, other: TriMesh) -> TriMesh:
        return TriMesh(
            np.vstack([self.vertices_mm, other.vertices_mm]),
            np.vstack([self.faces, other.faces + len(self.vertices_mm)]),
        )

    def area_mm2(self) -> float:
        v = self.vertices_mm[self.faces]
        return float(0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum())

    def mirrored_x(self) -> TriMesh:
        """The mirror image about the yz plane (x -> -x), faces turned so normals still point out."""
        m = self.transformed(np.diag([-1.0, 1.0, 1.0, 1.0]))
        m.faces = m.faces[:, ::-1].copy()
        return m

    def sample_points(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points spread uniformly over the surface (area-weighted triangles, uniform inside each)."""
        v = self.vertices_mm[self.faces]
        area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
        if n <= 0 or len(v) == 0 or area.sum() <= 0:
            return np.zeros((0, 3))
        tri = rng.choice(len(v), size=n, p=area / area.sum())
        a, b = rng.random(n), rng.random(n)
        flip = a + b > 1.0
        a[flip], b[flip] = 1.0 - a[flip], 1.0 - b[flip]
        t = v[tri]
        return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def box_mesh(center, half, yaw_rad: float = 0.0) -> TriMesh:
    """A box of half sizes ``half`` (mm) centred at ``center``, turned by ``yaw_rad`` about z."""
    sx, sy, sz = half
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)], dtype=float)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    v = corners @ R.T + np.asarray(center, float)
    # indices: bit2=x, bit1=y, bit0=z
    f = [
        (0, 2, 6), (0, 6, 4),  # z-
        (1, 5, 7), (1, 7, 3),  # z+
        (0, 1, 3), (0, 3, 2),  # x-
        (4, 6, 7), (4, 7, 5),  # x+
        (0, 4, 5), (0, 5, 1),  # y-
        (2, 3, 7), (2, 7, 6),  # y+
    ]
    return TriMesh(v, np.array(f, dtype=np.int64))
