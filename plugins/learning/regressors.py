"""Baseline regressors ``gpr`` and ``svr``: fit with scikit-learn, predict in closed form.

Wrap handling (both): the target is (sin θ, cos θ); the prediction is atan2 of the two
outputs, so a set whose angles straddle 0°/360° is continuous for the regressor.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from pipeline_core.limits import Seed
from pipeline_core.params import StrictModel

from .angles import from_sincos, sincos_std_deg, to_sincos
from .contract import Fitted
from .gp import (
    RowLimit,
    bound_rows,
    fit_sklearn_gp,
    in_batches,
    kernel_params,
    matern32,
    pairwise_dist,
    sk_kernel,
    standardizer,
)
from .modelio import require


class GprParams(RowLimit):
    standardize: bool = Field(True, description="z-score each wrench column before the isotropic kernel")
    n_restarts: int = Field(2, ge=0, le=20, description="extra seeded L-BFGS-B restarts of the LML optimiser")
    noise_init: float = Field(1e-2, gt=0, le=1, description="initial σ_n² of the White term (sin/cos units)")
    seed: Seed = Field(0, description="seed (0..2**32-1) of the optimiser restarts")


class SvrParams(StrictModel):
    standardize: bool = Field(True, description="z-score each wrench column")
    C: float = Field(1.0, gt=0, description="SVR regularisation")
    epsilon: float = Field(0.05, ge=0, description="epsilon-tube on sin and cos")
    gamma: float | None = Field(None, gt=0, description="RBF gamma; default 1 / (d · var(X)) ('scale')")


def _std_inputs(arrays: dict, wrench: np.ndarray) -> np.ndarray:
    q = np.atleast_2d(np.asarray(wrench, dtype=float))
    return (q - arrays["x_mean"]) / arrays["x_scale"]


# --------------------------------------------------------------------------- gpr


def fit_gpr(W: np.ndarray, theta_deg: np.ndarray, p: GprParams) -> Fitted:
    """GPR (eq. 7-9): Matern 3/2, σ, l and σ_n² by maximising the log marginal likelihood."""
    W, theta_deg, bounded = bound_rows(W, theta_deg, p, "gpr")
    mean, scale = standardizer(W, p.standardize)
    X = (W - mean) / scale
    gp = fit_sklearn_gp(X, to_sincos(theta_deg), seed=p.seed, n_restarts=p.n_restarts,
                        kernel=sk_kernel(noise=p.noise_init))
    s2, length, noise = kernel_params(gp.kernel_)
    arrays = {"x_mean": mean, "x_scale": scale, "X": X, "alpha": gp.alpha_, "L": gp.L_,
              "s2": np.array(s2), "length": np.array(length), "noise": np.array(noise)}
    info = {"sigma2": s2, "length_scale": length, "noise_var": noise,
            "log_marginal_likelihood": float(gp.log_marginal_likelihood_value_), **bounded}
    return Fitted("gpr", arrays, info, gp)


class GprPredictor:
    """Eq. (7) mean and eq. (8) variance, closed form."""

    method = "gpr"
    ARRAYS = ("x_mean", "x_scale", "X", "alpha", "L", "s2", "length", "noise")

    def __init__(self, arrays: dict, file: str = "<memory>"):
        require(arrays, self.ARRAYS, file)
        self.a = arrays
        self.s2, self.length = float(arrays["s2"]), float(arrays["length"])

    def predict_sincos(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Q = _std_inputs(self.a, wrench)
        return in_batches(self._predict_sincos, Q, len(self.a["X"]), Q.shape[1])

    def _predict_sincos(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from scipy.linalg import solve_triangular

        Ks = matern32(pairwise_dist(Q, self.a["X"]), self.s2, self.length)
        sc = Ks @ self.a["alpha"]
        v = solve_triangular(self.a["L"], Ks.T, lower=True)
        var = self.s2 - np.einsum("nm,nm->m", v, v)  # eq. (8), latent (no σ_n²)
        return sc, var

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sc, var = self.predict_sincos(wrench)
        return from_sincos(sc), sincos_std_deg(sc, var)


# --------------------------------------------------------------------------- svr


def fit_svr(W: np.ndarray, theta_deg: np.ndarray, p: SvrParams) -> Fitted:
    """Two ε-SVRs with an RBF kernel, on sin θ and on cos θ."""
    from sklearn.svm import SVR

    mean, scale = standardizer(W, p.standardize)
    X = (W - mean) / scale
    gamma = p.gamma if p.gamma is not None else 1.0 / (X.shape[1] * max(float(X.var()), 1e-12))
    Y = to_sincos(theta_deg)
    coef = np.zeros((len(X), 2))
    intercept = np.zeros(2)
    models = []
    for j in range(2):
        m = SVR(kernel="rbf", C=p.C, epsilon=p.epsilon, gamma=gamma).fit(X, Y[:, j])
        coef[m.support_, j] = m.dual_coef_[0]
        intercept[j] = m.intercept_[0]
        models.append(m)
    arrays = {"x_mean": mean, "x_scale": scale, "X": X, "coef": coef, "intercept": intercept,
              "gamma": np.array(gamma)}
    info = {"gamma": gamma, "n_support": [int(len(m.support_)) for m in models]}
    return Fitted("svr", arrays, info, models)


class SvrPredictor:
    """``Σ_i c_i exp(-γ ||x - x_i||²) + b`` per output; SVR has no predictive variance (std NaN)."""

    method = "svr"
    ARRAYS = ("x_mean", "x_scale", "X", "coef", "intercept", "gamma")

    def __init__(self, arrays: dict, file: str = "<memory>"):
        require(arrays, self.ARRAYS, file)
        self.a = arrays
        self.gamma = float(arrays["gamma"])

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Q = _std_inputs(self.a, wrench)
        sc = in_batches(self._sincos, Q, len(self.a["X"]), Q.shape[1])
        return from_sincos(sc), np.full(len(Q), np.nan)

    def _sincos(self, Q: np.ndarray) -> np.ndarray:
        K = np.exp(-self.gamma * pairwise_dist(Q, self.a["X"]) ** 2)
        return K @ self.a["coef"] + self.a["intercept"]
