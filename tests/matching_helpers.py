"""Shared, cached inputs of the matching tests: the default variant's models and seeded scans.

Scans are coarser than the sensor (0.1 mm x 0.2 mm instead of 0.049 mm x 0.1 mm) to keep the
tests fast; benchmarks/bench_matching.py measures at the sensor's resolution.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from pipeline_core.variant import Variant

TEST_SCAN = {"resolution_x_mm": 0.1, "pitch_y_mm": 0.2}


def variant(**kw) -> Variant:
    return Variant(**kw)


@lru_cache(maxsize=4)
def models(variant_json: str | None = None):
    from earphone_plugins.matching.cache import variant_models

    v = Variant.model_validate_json(variant_json) if variant_json else Variant()
    return variant_models(v)


@lru_cache(maxsize=16)
def brace_scan(seed: int, tilt_deg: float = 0.0):
    from earphone_plugins.matching.synthetic import synthetic_brace_scan

    return synthetic_brace_scan(Variant(), seed, tilt_deg=tilt_deg, **TEST_SCAN)


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error mm, rotation error deg)."""
    from earphone_plugins.matching.register import rotation_angle_deg

    return float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3])), rotation_angle_deg(T_est[:3, :3], T_true[:3, :3])
