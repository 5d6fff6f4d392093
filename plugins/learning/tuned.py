"""Fair baselines: SVR and GPR whose hyper-parameters are chosen by cross-validation on the
training set only, each on (sin θ, cos θ) targets and on raw angles.

* ``svr_cv`` / ``gpr_cv``: targets (sin θ, cos θ), prediction atan2 — wrap-safe.
* ``svr_cv_raw`` / ``gpr_cv_raw``: the target is θ' in degrees as recorded, prediction taken mod 360 —
  **the paper's likely form** (it names no angle encoding; a regressor on raw degrees meets the
  0°/360° jump of a full circle of contacts).

CV: scikit-learn ``GridSearchCV`` with ``KFold(n_splits, shuffle=True, random_state=seed)`` over the
grid below, scored by the wrapped RMSE of the predicted angle (the figure Table III reports), on
the training wrenches only — the test poses are never seen. The winner is refit on the whole
training set and stored in the closed form of ``svr`` / ``gpr`` (the chosen values in the model's
``info.cv``). Grids (absolute, in the z-scored wrench space when ``standardize``):
SVR C ∈ 10^[-1..4], ε ∈ {0.01, 0.05, 0.2} (sin/cos units; ×57.3 for degrees), γ ∈ 10^[-4..1];
GPR (Matern 3/2, σ² = 1 on the scaled target) l ∈ 10^[-1..3], σ_n² ∈ {1e-4, 1e-3, 1e-2, 1e-1}
(``tuned_cv.SVR_GRID`` / ``GPR_GRID``).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from pipeline_core.params import StrictModel

from .angles import from_sincos, sincos_std_deg
from .contract import Fitted
from .gp import matern32, pairwise_dist
from .modelio import require


class TunedParams(StrictModel):
    standardize: bool = Field(True, description="z-score each wrench column (the grids are in that space)")
    n_splits: int = Field(5, ge=2, le=20, description="k of the k-fold cross-validation")
    seed: int = Field(0, description="seed of the fold shuffling")


def make_fit(kind: str, target: str, name: str):
    def fit(W, theta_deg, p: TunedParams) -> Fitted:
        from .tuned_cv import fit_tuned  # scikit-learn: imported when a model is fitted, not at registration

        return fit_tuned(kind, target, np.asarray(W, float), np.asarray(theta_deg, float), name,
                         standardize=p.standardize, n_splits=p.n_splits, seed=p.seed)

    fit.__name__ = f"fit_{name}"
    return fit


class TunedPredictor:
    """Closed form of a tuned ``svr``/``gpr`` on sin/cos or raw targets (std: the GP's eq. 8; NaN for SVR)."""

    method = "tuned"
    ARRAYS = ("x_mean", "x_scale", "X", "raw")

    def __init__(self, arrays: dict, file: str = "<memory>"):
        require(arrays, self.ARRAYS, file)
        self.a = arrays
        self.raw = bool(float(arrays["raw"]))
        self.is_gp = "alpha" in arrays
        if not self.is_gp:
            require(arrays, ("coef", "intercept", "gamma"), file)
        else:
            require(arrays, ("alpha", "L", "s2", "length", "y_mean", "y_scale"), file)

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Q = (np.atleast_2d(np.asarray(wrench, float)) - self.a["x_mean"]) / self.a["x_scale"]
        d = pairwise_dist(Q, self.a["X"])
        if not self.is_gp:
            out = np.exp(-float(self.a["gamma"]) * d**2) @ self.a["coef"] + self.a["intercept"]
            theta = out[:, 0] % 360.0 if self.raw else from_sincos(out)
            return theta, np.full(len(Q), np.nan)
        from scipy.linalg import solve_triangular

        s2 = float(self.a["s2"])
        Ks = matern32(d, s2, float(self.a["length"]))
        out = (Ks @ self.a["alpha"]) * self.a["y_scale"] + self.a["y_mean"]
        v = solve_triangular(self.a["L"], Ks.T, lower=True)
        var = np.maximum(s2 - np.einsum("nm,nm->m", v, v), 0.0)
        if self.raw:
            return out[:, 0] % 360.0, np.minimum(np.sqrt(var) * float(self.a["y_scale"][0]), 180.0)
        return from_sincos(out), sincos_std_deg(out, var)


def register_tuned(register) -> None:
    """The four tuned baselines, through the open registry."""
    for kind, label in (("svr", "SVR, RBF kernel"), ("gpr", "GPR, Matern 3/2")):
        for target, suffix, what in (("sincos", "_cv", "on (sin θ, cos θ)"),
                                     ("raw", "_cv_raw", "on raw degrees (the paper's likely form)")):
            name = f"{kind}{suffix}"
            pred = type(f"{name.title().replace('_', '')}Predictor", (TunedPredictor,), {"method": name})
            register.method(name, params=TunedParams, fit=make_fit(kind, target, name), predictor=pred,
                            description=f"{label}, hyper-parameters by {TunedParams().n_splits}-fold CV on the "
                                        f"training set, {what}")
