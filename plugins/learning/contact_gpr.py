"""``contact_gpr``: our own design — physics-informed, outlier-robust.

1. **Physics (eq. 3).** For one point contact, T = p × F. The line of action is
   ``p = (F × T)/|F|² + λF``; it meets the horn's contact plane z_S = z_c at the contact point
   P, whose direction ψ = atan2(P_y, P_x) in {S} is the contact's angle. θ_phys = ψ + c.
   z_c (metres) and the convention offset c (≈180°: OO′ points away from the contact) are
   fitted on the training set by a grid search on the *median* wrapped error, so a few bad
   contacts cannot pull them.
2. **Outliers.** Training samples whose physics residual ``wrap(θ' − θ_phys)`` lies beyond
   ``max(k·1.4826·MAD, min_outlier_deg)`` of the median are dropped (non-point contacts,
   interference); the rule and what was dropped are stored in the model.
3. **Residual GP.** A Matern-3/2 GP (σ, l, σ_n² by LML) learns the remaining residual (deg)
   from the contact direction (cos ψ, sin ψ) and the force direction F/|F|: far from the
   training data its mean returns to 0, i.e. to pure physics, which is what generalises to
   unseen poses and force levels.

Wrap handling: ψ comes from atan2 (no wrap issue); the GP target is the wrapped residual,
small and far from ±180°; the output is taken mod 360.
std (deg): the GP's predictive std of the residual, plus the inlier residual spread; a
wrench whose contact point lies far from the taught contact radius (not a point contact)
gets its std inflated by the mismatch, so a caller can reject it.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from pipeline_core.errors import UserInputError
from pipeline_core.limits import Seed

from .angles import circmean_deg, wrap180, wrap360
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
)
from .modelio import require


class ContactGprParams(RowLimit):
    z_min_mm: float = Field(-200.0, description="search range of the contact plane z_c (mm, in {S})")
    z_max_mm: float = Field(200.0, description="search range of the contact plane z_c (mm, in {S})")
    z_step_mm: float = Field(0.5, gt=0, description="grid step of the z_c search")
    outlier_k: float = Field(3.0, gt=0, description="k of the k·MAD outlier rule on physics residuals")
    min_outlier_deg: float = Field(4.0, ge=0, description="never call a residual below this an outlier")
    residual_gp: bool = Field(True, description="learn the residual with a GP (false: physics only)")
    n_restarts: int = Field(1, ge=0, le=20, description="extra LML optimiser restarts")
    seed: Seed = Field(0, description="seed (0..2**32-1) of the optimiser restarts")


def contact_point(wrench: np.ndarray, z_c: float) -> np.ndarray:
    """(n, 3) contact points in {S} (metres) from T = p × F, on the plane z = z_c."""
    W = np.atleast_2d(np.asarray(wrench, dtype=float))
    F, T = W[:, :3], W[:, 3:6]
    f2 = np.maximum(np.einsum("ij,ij->i", F, F), 1e-12)
    p0 = np.cross(F, T) / f2[:, None]
    fz = np.where(np.abs(F[:, 2]) > 1e-9, F[:, 2], 1e-9)
    lam = (z_c - p0[:, 2]) / fz
    return p0 + lam[:, None] * F


def contact_angle_deg(wrench: np.ndarray, z_c: float) -> np.ndarray:
    p = contact_point(wrench, z_c)
    return np.rad2deg(np.arctan2(p[:, 1], p[:, 0])) % 360.0


def _features(wrench: np.ndarray, z_c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    W = np.atleast_2d(np.asarray(wrench, dtype=float))
    p = contact_point(W, z_c)
    psi = np.arctan2(p[:, 1], p[:, 0])
    F = W[:, :3]
    fdir = F / np.maximum(np.linalg.norm(F, axis=1), 1e-12)[:, None]
    X = np.column_stack([np.cos(psi), np.sin(psi), fdir])
    return X, np.rad2deg(psi) % 360.0, np.hypot(p[:, 0], p[:, 1])


def _fit_plane(W: np.ndarray, theta: np.ndarray, p: ContactGprParams) -> tuple[float, float, float]:
    """Grid search of (z_c, c) minimising the median wrapped residual."""
    best = (np.inf, 0.0, 0.0)
    for z_mm in np.arange(p.z_min_mm, p.z_max_mm + 1e-9, p.z_step_mm):
        psi = contact_angle_deg(W, z_mm / 1e3)
        c = circmean_deg(theta - psi)
        med = float(np.median(np.abs(wrap180(theta - psi - c))))
        if med < best[0]:
            best = (med, z_mm / 1e3, c)
    _, z_c, c = best
    # refine c on the better half (robust to outliers)
    psi = contact_angle_deg(W, z_c)
    res = np.abs(wrap180(theta - psi - c))
    keep = res <= np.median(res)
    c = circmean_deg((theta - psi)[keep])
    return z_c, c, best[0]


def fit_contact_gpr(W: np.ndarray, theta_deg: np.ndarray, p: ContactGprParams) -> Fitted:
    W, theta_deg, bounded = bound_rows(W, theta_deg, p, "contact_gpr")
    z_c, c, _ = _fit_plane(W, theta_deg, p)
    X, psi, radius = _features(W, z_c)
    res = wrap180(theta_deg - psi - c)
    med = float(np.median(res))
    mad = float(np.median(np.abs(res - med))) * 1.4826
    limit = max(p.outlier_k * mad, p.min_outlier_deg)
    inlier = np.abs(res - med) <= limit
    if inlier.sum() < 3:
        raise UserInputError(f"contact_gpr: only {int(inlier.sum())} training contacts are consistent with a point "
                             "contact; check the dataset")
    radius_ref = float(np.median(radius[inlier]))
    radius_mad = float(np.median(np.abs(radius[inlier] - radius_ref))) * 1.4826 + 1e-6
    arrays = {"z_c": np.array(z_c), "c": np.array(c), "radius_ref": np.array(radius_ref),
              "radius_mad": np.array(radius_mad), "spread": np.array(max(mad, 1e-3)),
              "inlier": inlier.astype(float)}
    info = {"z_c_mm": z_c * 1e3, "offset_deg": c, "outlier_rule": f"|res - median| > max({p.outlier_k}·1.4826·MAD, "
            f"{p.min_outlier_deg}°) = {limit:.2f}°", "n_outliers": int((~inlier).sum()),
            "outliers": np.flatnonzero(~inlier).tolist(), **bounded}
    gp = None
    if p.residual_gp:
        scale = 30.0  # residuals in degrees -> about unit scale
        gp = fit_sklearn_gp(X[inlier], res[inlier, None] / scale, seed=p.seed, n_restarts=p.n_restarts,
                            kernel=sk_kernel(noise=1e-2))
        s2, length, noise = kernel_params(gp.kernel_)
        arrays.update({"X": X[inlier], "alpha": gp.alpha_ * scale, "L": gp.L_, "s2": np.array(s2),
                       "length": np.array(length), "noise": np.array(noise), "res_scale": np.array(scale)})
        info.update({"sigma2": s2, "length_scale": length, "noise_var": noise})
    return Fitted("contact_gpr", arrays, info, gp)


class ContactGprPredictor:
    method = "contact_gpr"
    ARRAYS = ("z_c", "c", "radius_ref", "radius_mad", "spread")

    def __init__(self, arrays: dict, file: str = "<memory>"):
        require(arrays, self.ARRAYS, file)
        self.a = arrays
        self.z_c, self.c = float(arrays["z_c"]), float(arrays["c"])
        self.has_gp = "alpha" in arrays

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        W = np.atleast_2d(np.asarray(wrench, dtype=float))
        return in_batches(self._predict, W, len(self.a["X"]) if self.has_gp else 1, W.shape[1])

    def _predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from scipy.linalg import solve_triangular

        X, psi, radius = _features(wrench, self.z_c)
        theta = psi + self.c
        var = np.full(len(X), float(self.a["spread"]) ** 2)
        if self.has_gp:
            s2, length, scale = float(self.a["s2"]), float(self.a["length"]), float(self.a["res_scale"])
            Ks = matern32(pairwise_dist(X, self.a["X"]), s2, length)
            theta = theta + (Ks @ self.a["alpha"])[:, 0]
            v = solve_triangular(self.a["L"], Ks.T, lower=True)
            var = var + np.maximum(s2 - np.einsum("nm,nm->m", v, v), 0.0) * scale**2
        # not a point contact at the taught radius: inflate std by the mismatch (deg per radius MAD)
        mism = np.abs(radius - float(self.a["radius_ref"])) / float(self.a["radius_mad"])
        std = np.sqrt(var) * (1.0 + np.maximum(mism - 3.0, 0.0))
        return wrap360(theta), np.minimum(std, 180.0)
