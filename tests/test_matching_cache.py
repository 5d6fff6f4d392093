"""Prepared models kept on disk: same arrays back, keyed by the mesh, corrupt files rebuilt."""

from __future__ import annotations

import numpy as np
import pytest

from earphone_plugins.matching.cache import cached_build, load_model
from earphone_plugins.parts import horn_mesh
from pipeline_core.variant import HornSpec, Variant


def test_cache_round_trip_and_keying(tmp_path):
    mesh = horn_mesh(Variant(), 0.0)
    built = cached_build(mesh, "horn", tmp_path)
    files = list(tmp_path.glob("horn-*.npz"))
    assert len(files) == 1
    loaded = load_model(files[0])
    for name in ("top_points_mm", "distance_grid_mm", "closest_grid_mm", "normal_grid", "edge_grid",
                 "near_crease_grid", "grid_origin_mm"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(built, name))
    assert loaded.height_mm == built.height_mm and loaded.name == "horn"
    q = np.array([[1.0, 2.0, 4.2], [0.0, 5.3, 1.0]])
    np.testing.assert_allclose(loaded.closest(q)[0], built.closest(q)[0])  # scene rebuilt from the mesh
    # another geometry gets another file
    cached_build(horn_mesh(Variant(horn=HornSpec(diameter_mm=9.0)), 0.0), "horn", tmp_path)
    assert len(list(tmp_path.glob("horn-*.npz"))) == 2


def test_corrupt_cache_file_is_rebuilt(tmp_path):
    mesh = horn_mesh(Variant(), 0.0)
    cached_build(mesh, "horn", tmp_path)
    f = next(tmp_path.glob("horn-*.npz"))
    f.write_bytes(b"not an npz")
    model = cached_build(mesh, "horn", tmp_path)
    assert model.footprint_area_mm2 > 0
    assert load_model(f).footprint_area_mm2 == model.footprint_area_mm2  # replaced by a good file


def _build_counter(monkeypatch):
    import earphone_plugins.matching.model as model_mod

    calls = []
    real = model_mod.build_model

    def counting(mesh, name, **kw):
        calls.append(name)
        return real(mesh, name, **kw)

    monkeypatch.setattr(model_mod, "build_model", counting)
    return calls


def test_truncated_or_swapped_cache_file_is_rebuilt(tmp_path, monkeypatch):
    calls = _build_counter(monkeypatch)
    small, big = horn_mesh(Variant(), 0.0), horn_mesh(Variant(horn=HornSpec(diameter_mm=9.0)), 0.0)
    cached_build(small, "horn", tmp_path)
    f_small = next(tmp_path.glob("horn-*.npz"))
    cached_build(small, "horn", tmp_path)
    assert calls == ["horn"]  # the second is read from disk
    f_small.write_bytes(f_small.read_bytes()[: f_small.stat().st_size // 2])  # torn mid-write
    a = cached_build(small, "horn", tmp_path)
    assert calls == ["horn", "horn"]
    cached_build(big, "horn", tmp_path)
    f_big = next(f for f in tmp_path.glob("horn-*.npz") if f != f_small)
    f_small.write_bytes(f_big.read_bytes())  # a readable file that holds another mesh than its name says
    b = cached_build(small, "horn", tmp_path)
    assert calls == ["horn", "horn", "horn", "horn"]
    assert b.footprint_area_mm2 == a.footprint_area_mm2


def test_changed_mesh_file_is_rebuilt_through_the_default_cache(tmp_path, monkeypatch):
    """The stage's default cache is the user's cache folder; editing the housing mesh in place (same path)
    builds a new model, never the stale one."""
    from earphone_plugins.matching.cache import default_cache_dir, variant_models
    from earphone_plugins.parts import housing_mesh
    from pipeline_core.variant import HousingSpec

    monkeypatch.setenv("EARPHONE_CELL_CACHE", str(tmp_path / "cache"))
    assert default_cache_dir() == tmp_path / "cache"
    calls = _build_counter(monkeypatch)
    stl = tmp_path / "housing.ply"

    def write_mesh(height_mm):
        import open3d as o3d

        m = housing_mesh(Variant(housing=HousingSpec(height_mm=height_mm)), side="left")
        tm = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(m.vertices_mm),
                                       o3d.utility.Vector3iVector(m.faces))
        assert o3d.io.write_triangle_mesh(str(stl), tm)

    write_mesh(6.0)
    v = Variant(housing=HousingSpec(model_mesh=str(stl)))
    first = variant_models(v, tmp_path, default_cache_dir())
    n_first = len(calls)
    assert {"left_housing", "right_housing"} <= set(calls)
    write_mesh(7.0)
    import os

    os.utime(stl, (stl.stat().st_atime, stl.stat().st_mtime + 5))
    second = variant_models(v, tmp_path, default_cache_dir())
    assert calls[n_first:] == ["left_housing", "right_housing"]
    assert second["left_housing"].height_mm == pytest.approx(first["left_housing"].height_mm + 1.0, abs=0.01)
