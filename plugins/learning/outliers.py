"""RMSE against the teaching-outlier rate: where AdaBoost's robustness should show.

The outliers are the two the paper names (V-C): *non-point contacts* ("the horn is not in point contact
with the housing when the sensed wrench is recorded": the contact model's line contact, the load split
between two rim points) and *interference* ("environmental interactions": an extra force at a random
point of the gripper) — and, as a third, the sim's stand-in for the first: a *mis-tilted press*
(``off_point``: a point contact beside the taught point, recorded with the taught θ'). Their rates are
parameters of the analytic contact model (``PoseSpec.p_line``, ``p_interference``, ``p_off_point``);
here one of them is set to each rate of a sweep in the **training** set (Pose 0,
45 points at 8°), the others to 0, and the methods are scored on **clean** test sets (Poses 0, 1, 2 at
15°, both rates 0, so a test-set outlier — an error no method can avoid — does not hide the effect of
the taught ones). Every (rate, repeat) uses the same seeds for every method (paired).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .contact_model import DEFAULT_POSES, generate
from .dataset import Dataset
from .table3 import TEST, TRAIN, _seed

if TYPE_CHECKING:
    from .registry import Methods

KINDS = {"non_point": "p_line", "interference": "p_interference", "off_point": "p_off_point"}
LABELS = {"non_point": "non-point (line) contacts", "interference": "interference",
          "off_point": "mis-tilted presses (sim's off_point)"}


def sweep_datasets(variant, seed: int, kind: str, rate: float, test_rates: float = 0.0):
    """Training set with ``kind`` at ``rate`` (the other kind 0), tests with both kinds at ``test_rates``."""
    field = KINDS[kind]

    def make(pose: int, n: int, spacing: float, k: int, rates: dict) -> Dataset:
        spec = DEFAULT_POSES[pose].model_copy(update=rates)
        d = generate(variant, spec, n_points=n, spacing_deg=spacing, seed=_seed(seed, k))
        return Dataset(d["wrench"], d["theta_deg"], f"<pose{pose} {kind}={rates}>", {"contact": d["kind"]})

    train_rates = {"p_line": 0.0, "p_interference": 0.0, "p_off_point": 0.0, field: rate}
    train = make(TRAIN["pose"], TRAIN["n_points"], TRAIN["spacing_deg"], 0, train_rates)
    clean = {"p_line": test_rates, "p_interference": test_rates, "p_off_point": 0.0}
    tests = [make(p, TEST["n_points"], TEST["spacing_deg"], 10 + p, clean) for p in TEST["poses"]]
    return train, tests


def run_sweep(variant, names: list[str], rates: list[float], repeats: int, seed: int,
              kinds: tuple[str, ...] = ("non_point", "interference"), progress=None, *, methods: Methods) -> dict:
    """``{"rates", "kinds", "methods", "repeats", "rmse": {kind: {method: [per rate: [per repeat: [RMSE of
    Pose 0, 1, 2]]]}}}`` for the methods ``names`` (among ``methods``, the installed ones)."""
    from .evaluate import evaluate

    out: dict = {"rates": list(rates), "kinds": list(kinds), "methods": list(names), "repeats": repeats,
                 "seed": seed, "poses": list(TEST["poses"]), "train": "Pose 0, 45 points at 8°, outliers at the rate",
                 "tests": "Poses 0, 1, 2, 24 points at 15°, no outliers", "rmse": {}}
    for kind in kinds:
        out["rmse"][kind] = {m: [] for m in names}
        for rate in rates:
            acc: dict = {m: [] for m in names}
            for r in range(repeats):
                train, tests = sweep_datasets(variant, seed + r, kind, rate)
                ev = evaluate(train, tests, names, methods=methods)
                for m in names:
                    acc[m].append(ev.methods[m]["rmse_deg"])
                if progress is not None:
                    progress(kind, rate, r)
            for m in names:
                out["rmse"][kind][m].append(acc[m])
    return out


def summary(result: dict) -> dict:
    """Per kind, method and rate: mean RMSE over poses and repeats with its 95 % bootstrap interval."""
    from .stats import bootstrap_mean_ci

    s: dict = {}
    for kind, rows in result["rmse"].items():
        s[kind] = {}
        for m, per_rate in rows.items():
            s[kind][m] = [bootstrap_mean_ci(np.mean(np.asarray(v, float), axis=1)) for v in per_rate]
    return s


def paired(result: dict, reference: str = "gpr") -> dict:
    """Per kind, method and rate: mean over the repeats of (method − reference) RMSE (mean over the poses),
    with its 95 % bootstrap interval: the same data for both, so the seeds' luck cancels."""
    from .stats import bootstrap_mean_ci

    out: dict = {}
    for kind, rows in result["rmse"].items():
        if reference not in rows:
            continue
        ref = [np.mean(np.asarray(v, float), axis=1) for v in rows[reference]]
        out[kind] = {m: [bootstrap_mean_ci(np.mean(np.asarray(v, float), axis=1) - r) for v, r in zip(per_rate, ref)]
                     for m, per_rate in rows.items() if m != reference}
    return out


def merge(results: list[dict]) -> dict:
    """One sweep of several (e.g. one run per kind) with the same rates, repeats and methods."""
    first = results[0]
    for r in results[1:]:
        for key in ("rates", "repeats", "methods", "seed"):
            if r[key] != first[key]:
                raise ValueError(f"sweeps differ in {key}: {first[key]} and {r[key]}")
    out = {**first, "kinds": [], "rmse": {}}
    for r in results:
        for kind in r["kinds"]:
            out["kinds"].append(kind)
            out["rmse"][kind] = r["rmse"][kind]
    return out


def plot(result: dict, path: Path) -> Path:
    """One panel per outlier kind: mean RMSE over Poses 0-2 (and repeats) against the training outlier rate,
    one line per method with its bootstrap interval as error bars."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline_core.files import write_atomic

    s = summary(result)
    rates = 100 * np.asarray(result["rates"], float)
    fig, axes = plt.subplots(1, len(s), figsize=(5.5 * len(s), 5.6), squeeze=False, sharey=True)
    styles = ["o-", "s-", "^-", "D-", "v-", "P-", "X-", "*-", "<-", ">-", "h-", "p-"]
    for ax, (kind, rows) in zip(axes[0], s.items()):
        for i, (m, cells) in enumerate(rows.items()):
            mean = np.array([c[0] for c in cells])
            lo = np.array([c[0] - (c[1][0] if c[1] else c[0]) for c in cells])
            hi = np.array([(c[1][1] if c[1] else c[0]) - c[0] for c in cells])
            ax.errorbar(rates + (i - len(rows) / 2) * 0.12, mean, yerr=[lo, hi], fmt=styles[i % len(styles)],
                        ms=4, lw=1.2, capsize=2, label=m)
        ax.set_yscale("log")
        ax.set_xlabel(f"training outlier rate: {LABELS[kind]} (%)")
        ax.set_title(f"{LABELS[kind]} in the taught set (Pose 0)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("wrapped RMSE on clean Poses 0-2 (deg, mean, 95 % CI)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8, frameon=False)
    fig.suptitle(f"RMSE against the teaching-outlier rate, analytic contact model, {result['repeats']} seeds",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomic(Path(path), buf.getvalue())
    return Path(path)
