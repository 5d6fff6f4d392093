"""``pipeline teach --active``: the next contact point to teach on the cell is the one where the current
model is least certain.

Candidates are the points φ = start + j·spacing (j = 0 .. 360/spacing - 1). The first ``n_start`` are
spread evenly over the circle. After that, a candidate's wrench is not known before it is pressed, so
it is estimated from the taught points: linear interpolation, along φ, between the wrenches of the
nearest taught points on either side (circular). The model (``method``, fitted on the points taught so
far) predicts its std there; the candidate with the largest std is taught next (ties: seeded). A
method without a std, or one that cannot be fitted on so few points yet, uses ``gpr``'s.

Each recorded contact is checked once ``MIN_CHECK`` points are taught (then the earlier ones are
checked too) by ``contact_gpr``'s physics residual rule on the points taught so far: θ' against the
direction of the contact point T = p × F gives (beyond max(3·1.4826·MAD, 4°) of the median: a
non-point contact, an interference, or a point contact that is not the one taught — the rim touched
beside the point, a mis-tilted press). A flagged press is dropped and its point taught once more;
flagged twice, the point is given up. Every press counts against ``n_points`` (the operator's time),
and the dropped presses are listed in the sidecar. (The label-free screen of ``pipeline select`` is
not used here: on the sim cell's contacts, with its 60 mm sensor-to-rim distance, it finds the
contact plane unreliably from a few points and flags good contacts.)
"""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .contract import Method

#: accepted points before the check judges a new press (its median and MAD need a population)
MIN_CHECK = 10


class ActivePlan:
    """The points of one active teaching session: ``method`` is the model taught (``contact_gpr`` by
    ``teach --active``), ``fallback`` the one whose std stands in where it gives none (``gpr``; default
    ``method`` itself)."""

    def __init__(self, spacing_deg: float, start_deg: float = 0.0, *, method: Method, fallback: Method | None = None,
                 seed: int = 0, n_start: int = 3, check: bool = True):
        n = max(int(round(360.0 / spacing_deg)), 1)
        self.candidates = (start_deg + np.arange(n) * spacing_deg) % 360.0
        self.method, self.n_start, self.check = method, n_start, check
        self.fallback = fallback or method
        self.rng = np.random.default_rng(seed)
        self.phi: list[float] = []
        self.W: list[np.ndarray] = []
        self.theta: list[float] = []
        self.rejected: list[dict] = []
        self.given_up: set[int] = set()
        self.retry: list[int] = []
        self.attempts: dict[int, int] = {}
        self.dropped_rows: list[int] = []  # rows accepted first, dropped when checked later (accepted order)
        self.scores: list[dict] = []

    # ----------------------------------------------------------------- choosing
    def _taught_idx(self) -> set[int]:
        return {int(np.argmin(np.abs(((self.candidates - f) + 180) % 360 - 180))) for f in self.phi}

    def open_candidates(self) -> np.ndarray:
        done = self._taught_idx() | self.given_up | set(self.retry)
        return np.array([j for j in range(len(self.candidates)) if j not in done], int)

    def next_phi(self) -> float | None:
        """The next point to press (None: every candidate is taught or given up)."""
        if self.retry:
            return float(self.candidates[self.retry[0]])
        open_ = self.open_candidates()
        if not len(open_):
            return None
        if len(self.phi) < self.n_start:
            target = (self.candidates[0] + len(self.phi) * 360.0 / self.n_start) % 360.0
            d = np.abs(((self.candidates[open_] - target) + 180) % 360 - 180)
            return float(self.candidates[open_[int(np.argmin(d))]])
        W_est = self.interpolated_wrench(self.candidates[open_])
        std = self._std(W_est)
        best = np.flatnonzero(std == std.max())
        j = open_[int(best[0]) if len(best) == 1 else int(self.rng.choice(best))]
        self.scores.append({"taught": len(self.phi), "phi_deg": float(self.candidates[j]), "std_deg": float(std.max())})
        return float(self.candidates[j])

    def interpolated_wrench(self, phis: np.ndarray) -> np.ndarray:
        """Wrench at each φ by linear interpolation along φ between the nearest taught points (circular)."""
        order = np.argsort(self.phi)
        f = np.asarray(self.phi, float)[order]
        Wt = np.asarray(self.W, float)[order]
        out = np.empty((len(phis), 6))
        for i, x in enumerate(np.asarray(phis, float)):
            after = np.searchsorted(f, x) % len(f)
            before = (after - 1) % len(f)
            gap = (f[after] - f[before]) % 360.0 or 360.0
            t = ((x - f[before]) % 360.0) / gap
            out[i] = (1 - t) * Wt[before] + t * Wt[after]
        return out

    def _std(self, W_est: np.ndarray) -> np.ndarray:
        from pipeline_core.errors import UserInputError

        from .dataset import Dataset
        from .methods import predictor, train

        ds = Dataset(np.asarray(self.W, float), np.asarray(self.theta, float))
        std = np.full(len(W_est), np.nan)
        with contextlib.suppress(UserInputError):  # too few points for the method yet: gpr's std below
            std = np.asarray(predictor(train(self.method, ds), self.method).predict(W_est)[1], float)
        if not np.all(np.isfinite(std)):
            std = np.asarray(predictor(train(self.fallback, ds), self.fallback).predict(W_est)[1], float)
        return std

    # ----------------------------------------------------------------- recording
    def flagged(self, W: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Rows that contact_gpr's residual rule calls outliers (no point contact, or not the taught one)."""
        from pipeline_core.errors import UserInputError

        from .contact_gpr import ContactGprParams, fit_contact_gpr

        try:
            return fit_contact_gpr(W, theta, ContactGprParams(residual_gp=False)).arrays["inlier"] < 0.5
        except UserInputError:
            return np.zeros(len(W), bool)

    def _reject(self, j: int, phi: float, why: str) -> None:
        again = self.attempts.get(j, 0) < 1
        self.attempts[j] = self.attempts.get(j, 0) + 1
        self.rejected.append({"phi_deg": float(phi), "reason": why, "action": "taught again" if again else "given up"})
        if again:
            self.retry.append(j)
        else:
            self.given_up.add(j)

    def record(self, phi: float, wrench, theta: float) -> bool:
        """Take a pressed point; False if it is flagged (then it is taught again, or given up)."""
        w = np.asarray(wrench, float)
        j = int(np.argmin(np.abs(((self.candidates - phi) + 180) % 360 - 180)))
        if j in self.retry:
            self.retry.remove(j)
        n = len(self.W)
        if self.check and n + 1 >= MIN_CHECK:
            W = np.vstack([*self.W, w])
            th = np.array([*self.theta, theta])
            bad = self.flagged(W, th)
            if n + 1 == MIN_CHECK:  # the points taught before the check could run: check them now
                for i in sorted((int(x) for x in np.flatnonzero(bad[:-1])), reverse=True):
                    f = self.phi.pop(i)
                    self.W.pop(i)
                    self.theta.pop(i)
                    self.dropped_rows.append(i)
                    self._reject(int(np.argmin(np.abs(((self.candidates - f) + 180) % 360 - 180))), f,
                                 "no point contact / not the taught one (checked later)")
            if bad[-1]:
                self._reject(j, phi, "no point contact / not the taught one")
                return False
        self.phi.append(float(phi))
        self.W.append(w)
        self.theta.append(float(theta))
        return True

    def forget_last(self) -> float | None:
        """Undo the last accepted press (the operator's redo): its point is pressed again next. Returns its φ."""
        if not self.phi:
            return None
        phi = self.phi.pop()
        self.W.pop()
        self.theta.pop()
        self.retry.insert(0, self._index(phi))
        return phi

    def give_up(self, phi: float) -> None:
        """The operator skipped this point: it is not proposed again."""
        j = self._index(phi)
        if j in self.retry:
            self.retry.remove(j)
        self.given_up.add(j)

    def _index(self, phi: float) -> int:
        return int(np.argmin(np.abs(((self.candidates - phi) + 180) % 360 - 180)))

    def take_dropped(self) -> list[int]:
        """Rows of the accepted list dropped by the later check, in the order to pop them (then cleared)."""
        out, self.dropped_rows = self.dropped_rows, []
        return out

    def info(self) -> dict:
        return {"rule": "largest predictive std of the model at the wrench interpolated along φ; contact_gpr "
                        "residual check with one re-teach", "method": self.method.name, "n_start": self.n_start,
                "order_phi_deg": self.phi, "rejected": self.rejected, "scores": self.scores}
