"""A k-NN regressor of the corrective angle θ from taught contact wrenches.

θ is the circular mean of the k taught contacts nearest in (z-scored) wrench space; its std the
circular standard deviation of those k angles. Reading the taught CSV, validating it and writing
the model file (.npz, no pickle) is the learning plugin's: this module only fits and predicts.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from earphone_plugins.learning.contract import Fitted
from earphone_plugins.learning.modelio import require

METHOD = "knn_theta"


class KnnParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    k: int = Field(3, ge=1, le=50, description="neighbours averaged")


def fit_knn(wrench: np.ndarray, theta_deg: np.ndarray, p: KnnParams) -> Fitted:
    """k-NN keeps the taught points: the model file holds them, their scale and k."""
    scale = wrench.std(axis=0) + 1e-9
    arrays = {"W": wrench / scale, "scale": scale, "theta_deg": np.asarray(theta_deg, float), "k": np.array(p.k)}
    return Fitted(METHOD, arrays, {"n": int(len(wrench)), "k": min(p.k, len(wrench))})


class KnnPredictor:
    method = METHOD
    ARRAYS = ("W", "scale", "theta_deg", "k")

    def __init__(self, arrays: dict, file: str = "<memory>"):
        require(arrays, self.ARRAYS, file)
        self.W, self.scale = np.asarray(arrays["W"], float), np.asarray(arrays["scale"], float)
        self.u = np.exp(1j * np.deg2rad(np.asarray(arrays["theta_deg"], float)))
        self.k = max(1, min(int(arrays["k"]), len(self.W)))

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.atleast_2d(np.asarray(wrench, float)) / self.scale
        d = np.linalg.norm(q[:, None, :] - self.W[None, :, :], axis=2)
        nn = np.argsort(d, axis=1, kind="stable")[:, : self.k]
        m = self.u[nn].mean(axis=1)
        theta = np.rad2deg(np.angle(m)) % 360.0
        std = np.rad2deg(np.sqrt(-2.0 * np.log(np.clip(np.abs(m), 1e-12, 1.0))))
        return theta, std
