"""The simulated controller's move arguments, checked, and its rest-to-rest motion profile (``moveJ``, ``moveL``)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def check_pose(pose, what: str) -> np.ndarray:
    """``pose`` as 6 floats [x, y, z, rx, ry, rz]; ValueError naming ``what`` unless all are finite."""
    v = np.asarray(pose, dtype=float)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what} needs a pose of 6 finite values [x, y, z, rx, ry, rz], got {pose!r}")
    return v


def check_motion(speed: float, acceleration: float, what: str) -> None:
    """ValueError naming ``what`` unless speed and acceleration are finite and > 0."""
    if not (math.isfinite(speed) and speed > 0 and math.isfinite(acceleration) and acceleration > 0):
        raise ValueError(f"{what} needs speed and acceleration > 0, got {speed!r}, {acceleration!r}")


def trapezoid(dist: float, vmax: float, amax: float) -> tuple[float, Callable[[float], float]]:
    """Duration and s(t) in [0, 1] for a rest-to-rest move of length ``dist``."""
    if dist < 1e-12:
        return 0.0, lambda t: 1.0
    vmax, amax = max(vmax, 1e-9), max(amax, 1e-9)
    ta = vmax / amax
    if amax * ta * ta >= dist:  # triangle
        ta = math.sqrt(dist / amax)
        vmax = amax * ta
    tc = (dist - amax * ta * ta) / vmax
    T = 2 * ta + tc

    def s(t: float) -> float:
        if t <= 0:
            return 0.0
        if t < ta:
            x = 0.5 * amax * t * t
        elif t < ta + tc:
            x = 0.5 * amax * ta * ta + vmax * (t - ta)
        elif t < T:
            r = T - t
            x = dist - 0.5 * amax * r * r
        else:
            x = dist
        return x / dist

    return T, s
