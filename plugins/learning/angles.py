"""Circular helpers: theta is an angle, so errors wrap at 0/360 degrees.

Every method predicts an angle in [0, 360) and is scored with the wrapped error
``|wrap180(pred - true)|``, never the raw difference.
"""

from __future__ import annotations

import numpy as np


def wrap180(a_deg) -> np.ndarray:
    """Map degrees into [-180, 180)."""
    return (np.asarray(a_deg, dtype=float) + 180.0) % 360.0 - 180.0


def wrap360(a_deg) -> np.ndarray:
    """Map degrees into [0, 360)."""
    return np.asarray(a_deg, dtype=float) % 360.0


def err_deg(pred_deg, true_deg) -> np.ndarray:
    """Absolute wrapped error in degrees, in [0, 180]."""
    return np.abs(wrap180(np.asarray(pred_deg, float) - np.asarray(true_deg, float)))


def to_sincos(theta_deg) -> np.ndarray:
    """(n,) degrees -> (n, 2) columns [sin, cos]: a wrap-free regression target."""
    t = np.deg2rad(np.asarray(theta_deg, dtype=float))
    return np.column_stack([np.sin(t), np.cos(t)])


def from_sincos(sc: np.ndarray) -> np.ndarray:
    """(n, 2) [sin, cos] -> (n,) degrees in [0, 360)."""
    sc = np.asarray(sc, dtype=float)
    return np.rad2deg(np.arctan2(sc[..., 0], sc[..., 1])) % 360.0


def sincos_std_deg(sc: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Std of atan2(s, c) in degrees for a predicted (s, c) with variance ``var`` on each
    component (first-order propagation, capped at 180 degrees)."""
    r = np.hypot(sc[..., 0], sc[..., 1])
    std = np.rad2deg(np.sqrt(np.maximum(var, 0.0)) / np.maximum(r, 1e-12))
    return np.minimum(std, 180.0)


def circmean_deg(a_deg, weights=None) -> float:
    """Circular mean in degrees, [0, 360)."""
    t = np.deg2rad(np.asarray(a_deg, dtype=float))
    w = np.ones_like(t) if weights is None else np.asarray(weights, dtype=float)
    return float(np.rad2deg(np.arctan2((w * np.sin(t)).sum(), (w * np.cos(t)).sum())) % 360.0)
