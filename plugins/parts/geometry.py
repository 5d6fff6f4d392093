"""Parametric housing and horn meshes (mm), and the housing's convex decomposition.

Frames
------
*Housing frame* ``{H}``: origin at the centre of the hole's opening on the top face, z up
(out of the hole), x towards the housing's side tab. A left housing has its tab at +x; the
right housing is its mirror image (tab at -x), so the two are told apart by shape.
*Horn frame* ``{N}``: origin at the centre of the horn's bottom face, z along the horn axis
(up, towards the gripper); the glue bead sits on the top rim at ``dispensing_angle_deg``
about z, measured from +x.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline_core.variant import Variant

from .filecheck import checked_mesh, precheck
from .mesh import TriMesh, box_mesh

TAB_WIDTH_FRAC = 0.45  # tab width as a fraction of the housing side
TAB_DEPTH_MM = 3.0  # how far the tab sticks out of the block
TAB_RISE_MM = 1.5  # how much higher than the top face the tab is
CHAMFER_MM = 3.0  # chamfer on one corner (breaks the mirror symmetry about x)


def side_sign(side: str) -> float:
    """+1 for a left housing, -1 for a right one (the mirror)."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return 1.0 if side == "left" else -1.0


def _footprint(variant: Variant) -> np.ndarray:
    """Outline of the block (counter-clockwise, mm, housing frame, left-handed version)."""
    a = variant.housing.outer_size_mm / 2
    c = min(CHAMFER_MM, a * 0.6)
    # chamfer the (-x, +y) corner
    return np.array([[-a, -a], [a, -a], [a, a], [-a + c, a], [-a, a - c]], dtype=float)


def _ray_polygon(poly: np.ndarray, ang: float) -> np.ndarray:
    d = np.array([np.cos(ang), np.sin(ang)])
    best = None
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        e = q - p
        M = np.array([d, -e]).T
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        t, u = np.linalg.solve(M, p)
        if t > 0 and -1e-9 <= u <= 1 + 1e-9 and (best is None or t < best):
            best = t
    return d * best


def housing_mesh(variant: Variant, side: str | None = None, segments: int = 96) -> TriMesh:
    """Surface mesh of the housing in its frame {H} (mm). ``side`` defaults to the variant's."""
    side = side or variant.side
    h = variant.housing
    r = h.hole_diameter_mm / 2
    poly = _footprint(variant)
    corner_angles = [float(np.arctan2(p[1], p[0])) for p in poly]
    angles = np.unique(np.concatenate([np.linspace(-np.pi, np.pi, segments, endpoint=False), corner_angles]))
    angles.sort()
    n = len(angles)
    circle = np.stack([r * np.cos(angles), r * np.sin(angles)], axis=1)
    outer = np.array([_ray_polygon(poly, a) for a in angles])
    z_top, z_bot, z_hole = 0.0, -h.height_mm, -h.hole_depth_mm
    verts: list[np.ndarray] = []
    faces: list[tuple[int, int, int]] = []

    def ring(xy, z):
        base = sum(len(v) for v in verts)
        verts.append(np.column_stack([xy, np.full(len(xy), z)]))
        return base

    c_top = ring(circle, z_top)
    o_top = ring(outer, z_top)
    c_bot = ring(circle, z_hole)
    o_bot = ring(outer, z_bot)
    for i in range(n):
        j = (i + 1) % n
        faces += [(c_top + i, o_top + i, o_top + j), (c_top + i, o_top + j, c_top + j)]  # top annulus
        faces += [(c_top + i, c_top + j, c_bot + j), (c_top + i, c_bot + j, c_bot + i)]  # hole wall
        faces += [(o_top + i, o_bot + i, o_bot + j), (o_top + i, o_bot + j, o_top + j)]  # outer wall
    base = sum(len(v) for v in verts)
    verts.append(np.array([[0.0, 0.0, z_hole], [0.0, 0.0, z_bot]]))
    for i in range(n):
        j = (i + 1) % n
        faces.append((base, c_bot + j, c_bot + i))  # hole bottom
        faces.append((base + 1, o_bot + i, o_bot + j))  # underside
    mesh = TriMesh(np.vstack(verts), np.array(faces, dtype=np.int64))
    a = h.outer_size_mm / 2
    tab_half = (TAB_DEPTH_MM / 2, a * TAB_WIDTH_FRAC, (h.height_mm + TAB_RISE_MM) / 2)
    tab = box_mesh((a + TAB_DEPTH_MM / 2 - 1e-3, -a * 0.25, -h.height_mm + tab_half[2]), tab_half)
    mesh = mesh.concat(tab)
    if side_sign(side) < 0:
        M = np.diag([-1.0, 1.0, 1.0, 1.0])
        mesh = mesh.transformed(M)
        mesh.faces = mesh.faces[:, ::-1].copy()  # keep outward normals after the mirror
    return mesh


def housing_collision_boxes(variant: Variant, side: str | None = None, segments: int = 24) -> list[dict]:
    """Convex decomposition of the housing for MuJoCo: boxes in {H}.

    The hole is a ring of ``segments`` overlapping boxes around the opening (MuJoCo collides
    convex hulls, so a mesh hole would be solid), a floor under the hole, and the tab.
    Each item: ``{"center_mm": (3,), "half_mm": (3,), "yaw_rad": float}``.
    """
    side = side or variant.side
    h = variant.housing
    r = h.hole_diameter_mm / 2
    a = h.outer_size_mm / 2
    wall = max(a - r, 0.5)
    boxes: list[dict[str, Any]] = []
    depth = h.hole_depth_mm
    # segments: tangential length slightly longer than the chord so neighbours overlap
    chord = 2 * (r + wall / 2) * np.tan(np.pi / segments) * 1.15
    for k in range(segments):
        ang = 2 * np.pi * k / segments
        rc = r + wall / 2
        boxes.append({
            "center_mm": np.array([rc * np.cos(ang), rc * np.sin(ang), -depth / 2]),
            "half_mm": np.array([wall / 2, chord / 2, depth / 2]),
            "yaw_rad": ang,
        })
    floor_h = h.height_mm - depth
    boxes.append({"center_mm": np.array([0.0, 0.0, -depth - floor_h / 2]),
                  "half_mm": np.array([a, a, floor_h / 2]), "yaw_rad": 0.0})
    tab_half = np.array([TAB_DEPTH_MM / 2, a * TAB_WIDTH_FRAC, (h.height_mm + TAB_RISE_MM) / 2])
    boxes.append({"center_mm": np.array([a + TAB_DEPTH_MM / 2, -a * 0.25, -h.height_mm + tab_half[2]]),
                  "half_mm": tab_half, "yaw_rad": 0.0})
    if side_sign(side) < 0:
        for b in boxes:
            b["center_mm"] = b["center_mm"] * np.array([-1.0, 1.0, 1.0])
            b["yaw_rad"] = np.pi - b["yaw_rad"]
    return boxes


def horn_mesh(variant: Variant, dispensing_angle_deg: float, segments: int = 64) -> TriMesh:
    """Horn in its frame {N} (mm): a cylinder plus a glue bead on the top rim."""
    hs = variant.horn
    r, H = hs.diameter_mm / 2, hs.height_mm
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    v = np.vstack([np.column_stack([ring, np.zeros(segments)]), np.column_stack([ring, np.full(segments, H)]),
                   np.array([[0, 0, 0], [0, 0, H]])])
    f = []
    for i in range(segments):
        j = (i + 1) % segments
        f += [(i, j, segments + j), (i, segments + j, segments + i)]
        f += [(2 * segments, j, i), (2 * segments + 1, segments + i, segments + j)]
    mesh = TriMesh(v.astype(float), np.array(f, dtype=np.int64))
    # bead: a row of small boxes along the rim, irregular in height (deterministic)
    width = np.deg2rad(hs.dispensing_width_deg)
    centre = np.deg2rad(dispensing_angle_deg)
    n = 7
    for k in range(n):
        a_k = centre - width / 2 + width * (k + 0.5) / n
        hk = 0.35 + 0.25 * np.sin(3.1 * k + 0.7) ** 2
        bead = box_mesh((0.8 * r * np.cos(a_k), 0.8 * r * np.sin(a_k), H + hk / 2),
                    (0.22 * r, r * width / n * 0.55, hk / 2), a_k)
        mesh = mesh.concat(bead)
    return mesh


def load_mesh_mm(path: str | Path) -> TriMesh:
    """Load an STL/OBJ/PLY mesh in millimetres through Open3D (imported only here)."""
    import open3d as o3d

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"mesh file not found: {path}")
    declared = precheck(path, mesh=True)  # a torn or hostile file: UserInputError naming it
    m = o3d.io.read_triangle_mesh(path)
    if len(m.triangles) == 0:
        raise ValueError(f"{path}: mesh has no triangles (no surface to match or collide)")
    return checked_mesh(path, np.asarray(m.vertices, dtype=float), np.asarray(m.triangles, dtype=np.int64), declared)


def part_mesh(variant: Variant, label: str, base_dir: str | Path | None = None,
              dispensing_angle_deg: float = 0.0) -> TriMesh:
    """The mesh the matcher looks for under ``label`` (``left_housing``, ``right_housing``, ``horn``, or a
    two-nest cell's ``horn_left`` / ``horn_right``), in the part's frame: the parametric part, or
    ``variant.housing.model_mesh`` (relative to ``base_dir``) for the left housing and its mirror image for
    the right one, as ``earphone_plugins.matching`` builds them."""
    if label in ("horn", "horn_left", "horn_right"):
        return horn_mesh(variant, dispensing_angle_deg=dispensing_angle_deg)
    side = label.removesuffix("_housing")
    if side not in ("left", "right"):
        raise ValueError(f"unknown part {label!r}: expected left_housing, right_housing or horn")
    if variant.housing.model_mesh:
        path = Path(variant.housing.model_mesh)
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        mesh = load_mesh_mm(path)
        return mesh.mirrored_x() if side == "right" else mesh
    return housing_mesh(variant, side=side)

