"""Active teaching (issue 17): with at most 15 taught points, the RMSE on Poses 0/1/2 against the
45-point uniform model (target: within 10 %), beside random selection of the same size (baseline),
in the same process, on the same data.

Protocol per seed (analytic contact model, the Table III protocol): the pool is Pose 0's 45 points at
8° (what the uniform model is trained on); ``pipeline select``'s rule picks K = 15 of them (label of a
row read only once it is chosen); the method is trained on those and scored on Poses 0, 1, 2 at 15°.
Ratios are mean RMSE over the seeds divided by the 45-point model's mean RMSE.

    OMP_NUM_THREADS=1 python -m benchmarks.bench_active [--quick] [--k 15] [--seeds 20]
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from benchmarks.common import Figure, print_table

AREA = "active"
#: (label, criterion, screen): the default of `pipeline select`, its parts, and the baseline
RULES = (("active (std + screen, default)", "std", True), ("active variance + screen", "variance", True),
         ("random + screen", "random", True), ("random (baseline)", "random", False))
METHODS = ("contact_gpr", "gpr", "adaboost_gpr_weighting", "adaboost_gpr_resample")


SEEDS = range(5, 25)


def measure(methods=METHODS, k: int = 15, seeds=SEEDS) -> dict:
    """{method: {"uniform45": (seeds, 3), label: (seeds, 3)}} RMSE (deg)."""
    from earphone_plugins.learning.active import select
    from earphone_plugins.learning.dataset import Dataset
    from earphone_plugins.learning.evaluate import evaluate
    from earphone_plugins.learning.registry import methods_of
    from earphone_plugins.learning.table3 import model_datasets
    from pipeline_core.plugins import get_plugins
    from pipeline_core.variant import Variant

    installed = methods_of(get_plugins())

    out = {m: {"uniform45": []} | {r[0]: [] for r in RULES} for m in methods}
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            d = model_datasets(Variant(), s, f"{tmp}/{s}")
            W, th = d.train.wrench, d.train.theta_deg
            for m in methods:
                out[m]["uniform45"].append(evaluate(d.train, d.tests, [m], methods=installed).methods[m]["rmse_deg"])
                for label, criterion, screen in RULES:
                    idx = select(W, k, seed=s, criterion=criterion, method=m, label=th, screen=screen,
                                 methods=installed)
                    ev = evaluate(Dataset(W[idx], th[idx]), d.tests, [m], methods=installed)
                    out[m][label].append(ev.methods[m]["rmse_deg"])
    return {m: {k_: np.asarray(v, float) for k_, v in rows.items()} for m, rows in out.items()}


def collect(quick: bool = False, k: int = 15, n_seeds: int | None = None) -> list[Figure]:
    n = n_seeds or (4 if quick else 20)
    res = measure(METHODS[:1] if quick else METHODS, k, range(5, 5 + n))
    figs: list[Figure] = []
    for m, rows in res.items():
        full = rows["uniform45"].mean(axis=0)
        for j, pose in enumerate((0, 1, 2)):
            active = rows[RULES[0][0]].mean(axis=0)[j]
            base = rows["random (baseline)"].mean(axis=0)[j]
            figs.append(Figure(AREA, f"{m} Pose {pose}: RMSE ratio, {k} active / 45 uniform ({n} seeds)",
                               active / full[j], "×", f"{k} random / 45 uniform", base / full[j],
                               target="<= 1.10"))
            for label, *_ in RULES[1:3]:
                figs.append(Figure(AREA, f"{m} Pose {pose}: RMSE ratio, {k} {label} / 45 uniform",
                                   rows[label].mean(axis=0)[j] / full[j], "×", f"{k} random / 45 uniform",
                                   base / full[j]))
        figs.append(Figure(AREA, f"{m}: 45-point uniform RMSE Pose 0/1/2 (deg, mean of {n} seeds) = "
                                 + " / ".join(f"{x:.2f}" for x in full), float(full.mean()), "deg"))
    return figs


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_active")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--k", type=int, default=15)
    ap.add_argument("--seeds", type=int, default=None)
    a = ap.parse_args()
    print_table(collect(quick=a.quick, k=a.k, n_seeds=a.seeds), "active teaching" + (" (quick)" if a.quick else ""))


if __name__ == "__main__":
    main()
