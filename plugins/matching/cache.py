"""On-disk cache of prepared models (``.npz``, arrays only, no pickle).

Building a model's grids takes about a second; a cell process that starts per brace can keep
them in ``model_cache_dir`` instead. The key hashes the mesh and the build parameters, so a
changed variant or mesh never reads a stale file; an unreadable file is rebuilt and replaced.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import fields
from pathlib import Path

import numpy as np

from earphone_plugins.parts import TriMesh

FORMAT = 1
_SCALARS = ("top_spacing_mm", "footprint_area_mm2", "height_mm", "base_z_mm", "grid_mm")


def model_key(mesh: TriMesh, name: str, **build_kw) -> str:
    h = hashlib.sha256()
    h.update(f"{FORMAT}|{name}|{sorted(build_kw.items())}".encode())
    h.update(np.ascontiguousarray(mesh.vertices_mm, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:20]


def save_model(model, path: Path) -> None:
    from pipeline_core.engine import write_atomic

    from .model import SurfaceModel

    arrays = {f.name: getattr(model, f.name) for f in fields(SurfaceModel)
              if isinstance(getattr(model, f.name), np.ndarray)}
    arrays.update({k: np.asarray(getattr(model, k)) for k in _SCALARS})
    buf = io.BytesIO()
    np.savez(buf, name=np.asarray(model.name), vertices_mm=model.mesh.vertices_mm, faces=model.mesh.faces,
             format=np.asarray(FORMAT), **arrays)
    write_atomic(path, buf.getvalue())


def load_model(path: Path):
    from .model import SurfaceModel

    with np.load(path, allow_pickle=False) as z:
        if int(z["format"]) != FORMAT:
            raise ValueError(f"cache format {int(z['format'])} != {FORMAT}")
        kw = {f.name: z[f.name] for f in fields(SurfaceModel) if f.name in z.files and f.name not in _SCALARS}
        kw.update({k: float(z[k]) for k in _SCALARS})
        kw.pop("name", None)
        return SurfaceModel(name=str(z["name"]), mesh=TriMesh(z["vertices_mm"], z["faces"]), **kw)


def cached_build(mesh: TriMesh, name: str, cache_dir: str | Path | None, **build_kw):
    """``build_model(mesh, name, **build_kw)``, read from / written to ``cache_dir`` if given."""
    from .model import build_model

    if cache_dir is None:
        return build_model(mesh, name, **build_kw)
    path = Path(cache_dir) / f"{name}-{model_key(mesh, name, **build_kw)}.npz"
    if path.exists():
        try:
            return load_model(path)
        except (OSError, ValueError, KeyError):
            pass  # unreadable or older format: rebuild and replace it
    model = build_model(mesh, name, **build_kw)
    save_model(model, path)
    return model
