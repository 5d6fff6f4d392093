"""Sweep throughput: trials per second with the local pool against serial, and Ray's per-trial
overhead against the local pool, on the same recipe and trials.

    python -m benchmarks.bench_sweep [--quick] [--recipe R] [--trials N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import Figure, print_table

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = "recipes/left_housing.yaml"
FALLBACK = "examples/earphone-cell-knn/recipes/knn_only.yaml"


def _sweep(recipe: str, trials: int, executor: str, jobs: int, vary: list[str]) -> float:
    out = tempfile.mkdtemp(prefix="bench-sweep-")
    try:
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "pipeline_core.cli", "sweep", recipe, "--trials", str(trials),
                            "--executor", executor, "--jobs", str(jobs), "--out", out, *vary],
                           capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"sweep failed: {r.stderr[-2000:]}")
        return wall
    finally:
        shutil.rmtree(out, ignore_errors=True)


def collect(quick: bool = False, recipe: str | None = None, trials: int | None = None) -> list[Figure]:
    recipe = recipe or (DEFAULT if (ROOT / DEFAULT).exists() else FALLBACK)
    n = trials or (4 if quick else 40)
    vary = ["--vary", "variant.horn.mass_g=uniform(2.5,3.5)"]
    serial = _sweep(recipe, n, "local", 1, vary)
    jobs = os.cpu_count() or 1
    local = _sweep(recipe, n, "local", jobs, vary)
    figs = [Figure("sweep", f"trials/s, local pool ({jobs} workers)", n / local, "trials/s",
                   "serial (1 process)", n / serial, better="higher", target="> 1 on >= 2 cores")]
    try:
        import ray  # noqa: F401

        ray_wall = _sweep(recipe, n, "ray", jobs, vary)
        figs.append(Figure("sweep", "per-trial wall, ray", ray_wall / n, "s", "local pool", local / n,
                           target="overhead small vs a trial"))
    except ImportError:
        pass
    return figs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--recipe")
    ap.add_argument("--trials", type=int)
    a = ap.parse_args()
    print_table(collect(a.quick, a.recipe, a.trials), "sweep benchmark")


if __name__ == "__main__":
    main()
