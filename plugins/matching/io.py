"""Reading scenes and models for ``pipeline match``: point clouds, height maps, meshes, units."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from earphone_plugins.parts import TriMesh
from pipeline_core.errors import Issue, UserInputError

CLOUD_EXT = {".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts"}
HEIGHTMAP_EXT = {".png", ".tif", ".tiff", ".npy"}
MESH_EXT = {".stl", ".obj", ".ply", ".off", ".gltf", ".glb"}
UNIT_MM = {"mm": 1.0, "m": 1000.0}


def _err(path, msg: str, field: str = "") -> UserInputError:
    return UserInputError([Issue(str(path), None, None, field, msg)])


def read_heightmap(path: Path, resolution_x: float | None, pitch_y: float | None,
                   z_resolution: float | None) -> np.ndarray:
    """(N, 3) points from a height map: x = col * resolution_x, y = row * pitch_y, z = value * z_res.

    16-bit PNG/TIFF: 0 means no data, ``z_resolution`` (units per count) is required. ``.npy``:
    a float array already in length units (NaN = no data) or an integer one like the images.
    """
    if resolution_x is None:
        raise _err(path, "a height map needs --resolution (pixel pitch along x, in the scene's units)",
                   "--resolution")
    pitch_y = resolution_x if pitch_y is None else pitch_y
    if path.suffix.lower() == ".npy":
        try:
            img = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise _err(path, f"cannot read as a numpy array: {exc}") from None
    else:
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(path) as im:
                img = np.array(im)
        except (UnidentifiedImageError, OSError) as exc:
            raise _err(path, f"cannot read image: {exc}") from None
    if img.ndim != 2:
        raise _err(path, f"expected a single-channel height map, got an array of shape {img.shape}")
    if np.issubdtype(img.dtype, np.integer):
        if z_resolution is None:
            raise _err(path, f"an integer ({img.dtype}) height map needs --z-resolution (units per count)",
                       "--z-resolution")
        valid = img > 0
        z = img.astype(float) * z_resolution
    elif np.issubdtype(img.dtype, np.floating):
        valid = np.isfinite(img)
        z = img.astype(float) * (1.0 if z_resolution is None else z_resolution)
    else:
        raise _err(path, f"unsupported height map dtype {img.dtype}")
    rows, cols = np.nonzero(valid)
    return np.column_stack([cols * resolution_x, rows * pitch_y, z[rows, cols]])


def read_scene(path: str | Path, resolution_x: float | None = None, pitch_y: float | None = None,
               z_resolution: float | None = None) -> np.ndarray:
    """Scene points (N, 3) in the file's own units and frame."""
    path = Path(path)
    if not path.exists():
        raise _err(path, "scene file not found")
    ext = path.suffix.lower()
    if ext in HEIGHTMAP_EXT:
        pts = read_heightmap(path, resolution_x, pitch_y, z_resolution)
    elif ext in CLOUD_EXT:
        import open3d as o3d

        pc = o3d.io.read_point_cloud(str(path))
        pts = np.asarray(pc.points, dtype=float)
    else:
        raise _err(path, f"unknown scene format {ext!r}; expected one of "
                   f"{', '.join(sorted(CLOUD_EXT | HEIGHTMAP_EXT))}")
    pts = pts[np.all(np.isfinite(pts), axis=1)] if len(pts) else pts.reshape(0, 3)
    if len(pts) == 0:
        raise _err(path, "scene is empty (no valid points)")
    return pts


def read_model_mesh(path: str | Path) -> TriMesh:
    """A mesh for matching, in its file's units, or a UserInputError naming the file."""
    path = Path(path)
    if not path.exists():
        raise _err(path, "model file not found")
    if path.suffix.lower() not in MESH_EXT:
        raise _err(path, f"unknown mesh format {path.suffix!r}; expected one of {', '.join(sorted(MESH_EXT))}")
    import open3d as o3d

    m = o3d.io.read_triangle_mesh(str(path))
    if len(m.triangles) == 0:
        raise _err(path, "model has no triangles: no surface to match (a point cloud is not a mesh)")
    return TriMesh(np.asarray(m.vertices, dtype=float), np.asarray(m.triangles, dtype=np.int64))


def check_units(model_extent_mm: float, scene_extent_mm: float, model_path, scene_path) -> None:
    """Catch a metre/millimetre mix-up from the extents (both given in mm after unit scaling)."""
    if scene_extent_mm < 0.3 * model_extent_mm:
        ratio = model_extent_mm / max(scene_extent_mm, 1e-12)
        hint = " - it looks like metres: pass --units m" if 200 < ratio < 5000 else ""
        raise _err(scene_path, f"scene extent {scene_extent_mm:.4g} mm is {ratio:.3g}x smaller than the model "
                   f"{model_path} ({model_extent_mm:.4g} mm){hint}; scene and model must share units", "units")
    if scene_extent_mm > 300 * model_extent_mm:
        ratio = scene_extent_mm / max(model_extent_mm, 1e-12)
        hint = " - the model looks like metres: pass --model-units m" if 200 < ratio < 1e5 else ""
        raise _err(model_path, f"model extent {model_extent_mm:.4g} mm is {ratio:.3g}x smaller than the scene "
                   f"{scene_path} ({scene_extent_mm:.4g} mm){hint}; scene and model must share units", "units")
