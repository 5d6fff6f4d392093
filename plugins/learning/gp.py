"""Gaussian-process pieces shared by ``gpr``, ``adaboost_gpr`` and ``contact_gpr``.

Eq. (9): ``k(W, W') = σ² (1 + √3 r / l) exp(-√3 r / l)``, ``r = ||W - W'||`` (Matern ν = 3/2),
evaluated here in closed form with numpy so prediction never goes through scikit-learn;
scikit-learn's GaussianProcessRegressor is used to *fit* (σ and l by maximising the log
marginal likelihood, L-BFGS-B with seeded restarts).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from pipeline_core.limits import limit
from pipeline_core.params import StrictModel

SQRT3 = float(np.sqrt(3.0))


def standardizer(W: np.ndarray, enabled: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per-column mean and scale of the training wrenches (identity if not ``enabled``).

    Forces (N) and torques (N·m) differ by two orders of magnitude; an isotropic kernel on
    raw W would ignore the torques, so by default every column is z-scored first.
    """
    d = W.shape[1]
    if not enabled:
        return np.zeros(d), np.ones(d)
    scale = W.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    return W.mean(axis=0), scale


def pairwise_dist(Q: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Euclidean distances (m, n) between rows of Q (m, d) and X (n, d)."""
    diff = Q[:, None, :] - X[None, :, :]
    return np.sqrt(np.einsum("mnd,mnd->mn", diff, diff))


def matern32(dist: np.ndarray, s2, length) -> np.ndarray:
    """Eq. (9) on precomputed distances; ``s2`` = σ², ``length`` = l (broadcast)."""
    a = SQRT3 * dist / length
    return s2 * (1.0 + a) * np.exp(-a)


def sk_kernel(length_scale_bounds=(1e-2, 1e4), constant_bounds=(1e-3, 1e5), noise: float | None = 1e-2,
              noise_bounds=(1e-6, 1.0)):
    """σ² · Matern(l, ν=3/2) [+ White(σ_n²)] for scikit-learn's fit."""
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    k = ConstantKernel(1.0, constant_bounds) * Matern(length_scale=1.0, length_scale_bounds=length_scale_bounds, nu=1.5)
    if noise is not None:
        k = k + WhiteKernel(noise, noise_bounds)
    return k


def kernel_params(kernel) -> tuple[float, float, float]:
    """(σ², l, σ_n²) of a fitted ``sk_kernel`` (σ_n² = 0 without a White term)."""
    p = kernel.get_params()
    if "k1__k1__constant_value" in p:  # (C * Matern) + White
        return float(p["k1__k1__constant_value"]), float(p["k1__k2__length_scale"]), float(p["k2__noise_level"])
    return float(p["k1__constant_value"]), float(p["k2__length_scale"]), 0.0


def fit_sklearn_gp(X: np.ndarray, Y: np.ndarray, *, seed: int, n_restarts: int, alpha=1e-10, kernel=None,
                   optimize: bool = True):
    """Fit scikit-learn's GPR (zero prior mean, targets not normalised, so the closed form
    ``k*ᵀ α`` reproduces its predictions exactly)."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor

    gp = GaussianProcessRegressor(
        kernel=kernel if kernel is not None else sk_kernel(),
        alpha=alpha,
        optimizer="fmin_l_bfgs_b" if optimize else None,
        n_restarts_optimizer=n_restarts,
        normalize_y=False,
        random_state=seed,
    )
    with warnings.catch_warnings():
        # a hyper-parameter at its bound is reported in the model info, not as a warning
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit(X, Y)
    return gp


# --------------------------------------------------------------------------- memory bounds


class RowLimit(StrictModel):
    """Training parameters bounding a Gaussian-process fit's memory (rows² floats)."""

    max_rows: int = Field(default_factory=lambda: limit("gp_train_rows"), ge=3, le=1_000_000,
                          description="most training rows of the Gaussian-process fit (memory grows as rows²); "
                                      "default: limit gp_train_rows")
    over_max_rows: Literal["refuse", "subsample"] = Field(
        "refuse", description="more rows than max_rows: refuse (exit 2) or fit on a seeded random subsample of "
                              "max_rows rows")


def bound_rows(W: np.ndarray, theta_deg: np.ndarray, p, method: str) -> tuple[np.ndarray, np.ndarray, dict]:
    """(W, θ, info) within ``p.max_rows``: refused with the figure named, or a seeded subsample."""
    from pipeline_core.errors import Issue, UserInputError

    n = len(W)
    if n <= p.max_rows:
        return W, theta_deg, {}
    if p.over_max_rows == "refuse":
        gib = 3 * 8 * n * n / 2**30
        raise UserInputError([Issue("--param", None, None, "max_rows",
                                    f"{method}: {n} training rows exceed max_rows = {p.max_rows} (the fit would need "
                                    f"about {gib:.3g} GiB); raise it with --param max_rows=N (evaluate: --param "
                                    f"{method}.max_rows=N; default: limit gp_train_rows, "
                                    "EARPHONE_CELL_LIMIT_GP_TRAIN_ROWS) or fit a subsample with --param "
                                    "over_max_rows=subsample")])
    keep = np.sort(np.random.default_rng([p.seed, n]).choice(n, size=p.max_rows, replace=False))
    return W[keep], theta_deg[keep], {"subsampled": {"rows": n, "kept": int(p.max_rows), "seed": p.seed}}


def in_batches(fn, Q: np.ndarray, n_train: int, width: int):
    """``fn(Q)`` evaluated on batches of query rows so that one batch's (rows, n_train, width)
    work arrays stay within limit predict_batch_bytes; results concatenated along rows."""
    rows = max(1, limit("predict_batch_bytes") // (8 * max(1, n_train) * (width + 4)))
    if len(Q) <= rows:
        return fn(Q)
    parts = [fn(Q[i:i + rows]) for i in range(0, len(Q), rows)]
    if isinstance(parts[0], tuple):
        return tuple(np.concatenate(p) for p in zip(*parts))
    return np.concatenate(parts)
