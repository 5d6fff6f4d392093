"""Learning: fit time, the hot-path predict of adaboost_gpr (closed form, eq. 10-11) against
scikit-learn member by member, and Table III accuracy of contact_gpr against adaboost_gpr.

    OMP_NUM_THREADS=1 python -m benchmarks.bench_learning [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import Figure, print_table

AREA = "learning"


def _median_s(fn, n: int) -> float:
    """Median wall time of ``n`` calls of ``fn`` (seconds)."""
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def collect(quick: bool = False) -> list[Figure]:
    from earphone_plugins.learning.adaboost import AdaBoostGprParams, AdaBoostGprPredictor, fit_adaboost_gpr
    from earphone_plugins.learning.contact_model import DEFAULT_POSES, generate
    from earphone_plugins.learning.dataset import Dataset
    from earphone_plugins.learning.methods import predictor, train
    from earphone_plugins.learning.registry import methods_of
    from earphone_plugins.learning.regressors import GprParams, fit_gpr
    from earphone_plugins.learning.table3 import model_datasets
    from pipeline_core.plugins import get_plugins
    from pipeline_core.variant import Variant

    methods = methods_of(get_plugins())

    v = Variant()
    d = generate(v, DEFAULT_POSES[0], n_points=45, spacing_deg=8.0, seed=1)
    W, th = d["wrench"], d["theta_deg"]
    figs: list[Figure] = []

    # fit: 45 samples, T = 10 (threshold 0.5° so boosting does not stop early)
    p = AdaBoostGprParams(n_members=10, threshold_deg=0.5)
    reps = 3 if quick else 5
    fit_adaboost_gpr(W, th, p)  # warm-up: imports scikit-learn outside the timing
    t_ada = _median_s(lambda: fit_adaboost_gpr(W, th, p), reps)
    t_gpr = _median_s(lambda: fit_gpr(W, th, GprParams(n_restarts=0)), reps)
    fitted = fit_adaboost_gpr(W, th, p)
    T = len(fitted.sklearn)
    figs.append(Figure(AREA, f"adaboost_gpr fit, n=45, T={T}", t_ada, "s", "one GPR fit (T=1)", t_gpr,
                       target="<= 1 s"))

    # hot path: one sample
    pred = AdaBoostGprPredictor(fitted.arrays)
    lb = fitted.arrays["log_beta"]
    q = W[7] * 1.02
    Xq = ((q - fitted.arrays["x_mean"]) / fitted.arrays["x_scale"])[None, :]

    def sk_members():
        acc = np.zeros((1, 2))
        for gp, b in zip(fitted.sklearn, lb):
            acc += b * gp.predict(Xq)
        return acc / lb.sum()

    n = 300 if quick else 2000
    for _ in range(50):
        pred.predict(q)
    t_closed = _median_s(lambda: pred.predict(q), n) * 1e6
    t_sk = _median_s(sk_members, max(50, n // 10)) * 1e6
    figs.append(Figure(AREA, f"adaboost_gpr predict 1 sample (closed form, T={T})", t_closed, "µs",
                       "sklearn member by member", t_sk, target="<= 25 µs"))
    cg = predictor(train(methods["contact_gpr"], Dataset(W, th)), methods["contact_gpr"])
    t_cg = _median_s(lambda: cg.predict(q), n) * 1e6
    figs.append(Figure(AREA, "contact_gpr predict 1 sample", t_cg, "µs", "adaboost_gpr closed form", t_closed))

    # Table III on the contact model, mean over seeds: contact_gpr vs adaboost_gpr (and the others)
    import tempfile

    from earphone_plugins.learning.evaluate import evaluate

    seeds = range(5, 7) if quick else range(5, 10)
    acc: dict[str, list] = {m: [] for m in ("svr", "gpr", "adaboost_gpr", "contact_gpr")}
    acc_trim: dict[str, list] = {m: [] for m in acc}
    with tempfile.TemporaryDirectory() as tmp:
        for s in seeds:
            data = model_datasets(v, s, f"{tmp}/{s}")
            ev = evaluate(data.train, data.tests, list(acc), methods=methods)
            for m in acc:
                acc[m].append(ev.methods[m]["rmse_deg"])
                acc_trim[m].append(ev.methods[m]["rmse_trimmed_deg"])
    for k, pose in enumerate((0, 1, 2)):
        ours = float(np.mean([r[k] for r in acc["contact_gpr"]]))
        base = float(np.mean([r[k] for r in acc["adaboost_gpr"]]))
        figs.append(Figure(AREA, f"Table III Pose {pose} RMSE, contact_gpr ({len(seeds)} seeds)", ours, "deg",
                           "adaboost_gpr", base, target="beat adaboost_gpr"))
        ours_t = float(np.mean([r[k] for r in acc_trim["contact_gpr"]]))
        base_t = float(np.mean([r[k] for r in acc_trim["adaboost_gpr"]]))
        figs.append(Figure(AREA, f"Table III Pose {pose} trimmed RMSE, contact_gpr", ours_t, "deg",
                           "adaboost_gpr", base_t))
        for m in ("gpr", "svr"):
            figs.append(Figure(AREA, f"Table III Pose {pose} RMSE, adaboost_gpr", base, "deg", m,
                               float(np.mean([r[k] for r in acc[m]]))))
    return figs


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_learning")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    print_table(collect(quick=a.quick), "learning benchmarks" + (" (quick)" if a.quick else ""))


if __name__ == "__main__":
    main()
