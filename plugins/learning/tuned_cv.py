"""The cross-validation behind :mod:`.tuned` (scikit-learn; imported only when a tuned model is fitted)."""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
from sklearn.model_selection import GridSearchCV, KFold
from sklearn.svm import SVR

from .angles import err_deg, from_sincos, to_sincos
from .contract import Fitted
from .gp import kernel_params, standardizer

SVR_GRID = {"C": list(np.logspace(-1, 4, 6)), "epsilon": [0.01, 0.05, 0.2], "gamma": list(np.logspace(-4, 1, 6))}
GPR_GRID = {"length_scale": list(np.logspace(-1, 3, 9)), "noise_level": [1e-4, 1e-3, 1e-2, 1e-1]}
RAW_EPS_SCALE = 57.29577951308232  # ε of the raw-degree SVR: the sin/cos tube in degrees


def _wrapped_rmse(est, X, theta_deg) -> float:
    """GridSearchCV scorer: minus the wrapped RMSE (deg) of the estimator's angle."""
    return -float(np.sqrt(np.mean(err_deg(est.predict(X), theta_deg) ** 2)))


class _AngleEstimator(RegressorMixin, BaseEstimator):
    """One kernel machine predicting θ in degrees, from sin/cos or raw targets."""

    def _y(self, theta_deg):
        return to_sincos(theta_deg) if self.target == "sincos" else np.asarray(theta_deg, float)[:, None]

    def _angle(self, out):
        return from_sincos(out) if self.target == "sincos" else np.asarray(out[:, 0], float) % 360.0


class SvrAngle(_AngleEstimator):
    def __init__(self, target: str = "sincos", C: float = 1.0, epsilon: float = 0.05, gamma: float = 0.1):
        self.target, self.C, self.epsilon, self.gamma = target, C, epsilon, gamma

    def fit(self, X, theta_deg):
        Y = self._y(theta_deg)
        eps = self.epsilon * (1.0 if self.target == "sincos" else RAW_EPS_SCALE)
        self.models_ = [SVR(kernel="rbf", C=self.C, epsilon=eps, gamma=self.gamma).fit(X, Y[:, j])
                        for j in range(Y.shape[1])]
        return self

    def predict(self, X):
        return self._angle(np.column_stack([m.predict(X) for m in self.models_]))


class GprAngle(_AngleEstimator):
    def __init__(self, target: str = "sincos", length_scale: float = 1.0, noise_level: float = 1e-2):
        self.target, self.length_scale, self.noise_level = target, length_scale, noise_level

    def fit(self, X, theta_deg):
        Y = self._y(theta_deg)
        self.y_mean_ = Y.mean(axis=0) if self.target == "raw" else np.zeros(Y.shape[1])
        self.y_scale_ = Y.std(axis=0).clip(1e-9) if self.target == "raw" else np.ones(Y.shape[1])
        k = (ConstantKernel(1.0, "fixed") * Matern(self.length_scale, "fixed", nu=1.5)
             + WhiteKernel(self.noise_level, "fixed"))
        self.gp_ = GaussianProcessRegressor(kernel=k, optimizer=None, alpha=1e-10, normalize_y=False)
        self.gp_.fit(X, (Y - self.y_mean_) / self.y_scale_)
        return self

    def predict(self, X):
        out = self.gp_.predict(X).reshape(len(X), -1) * self.y_scale_ + self.y_mean_
        return self._angle(out)


def cv_search(estimator, grid: dict, X: np.ndarray, theta_deg: np.ndarray, n_splits: int, seed: int):
    """GridSearchCV on the training set only; returns the fitted search (``best_params_`` etc.)."""
    n_splits = min(n_splits, len(X))
    search = GridSearchCV(estimator, grid, scoring=_wrapped_rmse,
                          cv=KFold(n_splits=n_splits, shuffle=True, random_state=seed), refit=True,
                          error_score="raise")
    search.fit(X, theta_deg)
    return search


def _cv_info(search) -> dict:
    best = {k: float(v) for k, v in search.best_params_.items()}
    return {"best": best, "cv_wrapped_rmse_deg": float(-search.best_score_), "n_candidates":
            len(search.cv_results_["params"]), "folds": search.n_splits_, "scope": "training set only"}


def fit_tuned(kind: str, target: str, W, theta_deg, name: str, *, standardize: bool, n_splits: int,
              seed: int) -> Fitted:
    """Method ``name``: ``kind`` (svr, gpr) on ``target`` (sincos, raw), its hyper-parameters by ``n_splits``-fold
    CV (folds shuffled with ``seed``) on the wrenches ``W`` (z-scored if ``standardize``)."""
    mean, scale = standardizer(W, standardize)
    X = (W - mean) / scale
    base = SvrAngle(target) if kind == "svr" else GprAngle(target)
    search = cv_search(base, SVR_GRID if kind == "svr" else GPR_GRID, X, theta_deg, n_splits, seed)
    est = search.best_estimator_
    arrays = {"x_mean": mean, "x_scale": scale, "X": X, "raw": np.array(1.0 if target == "raw" else 0.0)}
    if kind == "svr":
        coef = np.zeros((len(X), len(est.models_)))
        for j, m in enumerate(est.models_):
            coef[m.support_, j] = m.dual_coef_[0]
        arrays.update({"coef": coef, "intercept": np.array([m.intercept_[0] for m in est.models_]),
                       "gamma": np.array(est.gamma)})
    else:
        gp = est.gp_
        s2, length, noise = kernel_params(gp.kernel_)
        arrays.update({"alpha": gp.alpha_.reshape(len(X), -1), "L": gp.L_, "s2": np.array(s2),
                       "length": np.array(length), "noise": np.array(noise), "y_mean": est.y_mean_,
                       "y_scale": est.y_scale_})
    return Fitted(name, arrays, {"cv": _cv_info(search), "target": target}, search)


