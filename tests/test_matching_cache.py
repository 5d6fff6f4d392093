"""Prepared models kept on disk: same arrays back, keyed by the mesh, corrupt files rebuilt."""

from __future__ import annotations

import numpy as np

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
