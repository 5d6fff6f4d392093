"""``binned_theta``: the direction of the torque (tx, ty) in the sensor frame, cut into ``bins`` equal
sectors; θ of a wrench is the circular mean of the taught θ in its sector (the whole set's where a
sector holds no taught contact), its std the circular standard deviation there."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from earphone_plugins.learning.contract import Fitted
from earphone_plugins.learning.modelio import require

METHOD = "binned_theta"


class BinnedParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    bins: int = Field(12, ge=2, le=360, description="sectors of the torque direction")


def _sector(wrench: np.ndarray, bins: int) -> np.ndarray:
    w = np.atleast_2d(np.asarray(wrench, float))
    return (np.floor((np.arctan2(w[:, 4], w[:, 3]) % (2 * np.pi)) / (2 * np.pi) * bins).astype(int)) % bins


def _circular(u: np.ndarray) -> tuple[float, float]:
    m = u.mean()
    return float(np.rad2deg(np.angle(m)) % 360.0), float(np.rad2deg(np.sqrt(-2.0 * np.log(max(abs(m), 1e-12)))))


def fit_binned(wrench: np.ndarray, theta_deg: np.ndarray, p: BinnedParams) -> Fitted:
    u = np.exp(1j * np.deg2rad(np.asarray(theta_deg, float)))
    sector = _sector(wrench, p.bins)
    overall = _circular(u)
    table = np.array([_circular(u[sector == b]) if np.any(sector == b) else overall for b in range(p.bins)])
    return Fitted(METHOD, {"theta_deg": table[:, 0], "std_deg": table[:, 1]},
                  {"n": int(len(u)), "empty_bins": int(p.bins - len(np.unique(sector)))})


class BinnedPredictor:
    method = METHOD
    ARRAYS = ("theta_deg", "std_deg")

    def __init__(self, arrays: dict, file: str = "<memory>"):
        require(arrays, self.ARRAYS, file)
        self.theta, self.std = np.asarray(arrays["theta_deg"], float), np.asarray(arrays["std_deg"], float)

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = _sector(wrench, len(self.theta))
        return self.theta[s], self.std[s]
