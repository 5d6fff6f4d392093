"""The run report: what ``report.json`` holds, assembled from the run's cycle states."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import __version__
from .context import RunContext, RunState
from .errors import SafetyStop, StageFailed
from .recipe import LoadedRecipe

#: 2: ``metrics`` added; ``theta_deg`` and ``max_abs_wrench`` are written by the phase executor's plugin.
#: Line runs (a ``line:`` block) add ``cycles`` (one entry per brace) and the line plugin's ``line`` object.
REPORT_SCHEMA_VERSION = 2


def finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite(v) for v in x]
    if isinstance(x, np.generic):
        return finite(x.item())
    if isinstance(x, np.ndarray):
        return finite(x.tolist())
    return x


def _metrics(loaded: LoadedRecipe, metrics: Mapping[str, float | None],
             cycle_s: float | None) -> dict[str, dict[str, Any]]:
    """Every metric the recipe declares, with its unit and direction; ``None`` where not reported."""
    values = {**metrics, "cycle_time_s": cycle_s}
    return {name: {"value": values.get(name), "unit": m.unit, "better": m.better, "source": src}
            for name, (m, src) in loaded.metrics.items()}

def build_report(loaded: LoadedRecipe, seed: int, ctx: RunContext | None, error: BaseException | None,
                 wall_s: float) -> dict[str, Any]:
    """The report of a run of ``loaded`` (``ctx`` None: it ended before its context was built)."""
    st = ctx.state if ctx else RunState()
    cycles = ctx.cycles if ctx else []
    line_mode = loaded.recipe.line is not None
    cycle = _cycle_s(st)
    ok = bool(st.success) if error is None or isinstance(error, (StageFailed, SafetyStop)) else False
    report: dict[str, Any] = {
        "schema_version": REPORT_SCHEMA_VERSION,
        "pipeline_version": __version__,
        "recipe": loaded.recipe.name,
        "recipe_path": loaded.path,
        "seed": seed,
        "success": ok,
        "failure": st.failure or (f"{type(error).__name__}: {error}" if error else None),
        "cycle_time_s": cycle,
        "wall_s": wall_s,
        "stages": st.stages,
        "phases": st.phases,
        "safety_events": st.safety_events,
        "metrics": _metrics(loaded, st.metrics, cycle),
        "extra": dict(st.extra),
    }
    if not line_mode:
        return report
    # line mode: the run succeeds only if every brace did; figures are the worst over the braces
    failed = [c for c in cycles if c.success is False]
    report["success"] = ok and not failed
    if failed and (error is None or isinstance(error, (StageFailed, SafetyStop))):
        first = failed[0]
        report["failure"] = (f"{len(failed)} of {len(cycles)} brace(s) failed; first: brace "
                             f"{first.cycle_index}: {first.failure}")
    times = [t for t in (_cycle_s(c) for c in cycles) if t is not None]
    report["cycle_time_s"] = max(times) if times else None
    report["stages"] = _stage_totals(cycles)
    report["safety_events"] = [ev for c in cycles for ev in c.safety_events]
    report["metrics"] = _metrics(loaded, _worst_metrics(cycles, loaded.metrics), report["cycle_time_s"])
    report["cycles"] = [{"brace": c.cycle_index, "success": c.success, "failure": c.failure,
                         "cycle_start_s": c.cycle_start_s, "cycle_end_s": c.cycle_end_s,
                         "cycle_time_s": _cycle_s(c), "metrics": dict(c.metrics), "stages": c.stages,
                         "phases": c.phases, "safety_events": c.safety_events, "extra": c.extra}
                        for c in cycles]
    return report


def _cycle_s(st: RunState) -> float | None:
    if st.cycle_start_s is not None and st.cycle_end_s is not None:
        return st.cycle_end_s - st.cycle_start_s
    return None


def _stage_totals(cycles: list[RunState]) -> list[dict[str, Any]]:
    """One row per stage over all cycles: total, mean and max wall time, the cycles it ran in, errors."""
    rows: dict[str, dict[str, Any]] = {}
    for c in cycles:
        for r in c.stages:
            row = rows.setdefault(r["name"], {"name": r["name"], "kind": r["kind"], "plugin": r["plugin"],
                                              "wall_s": 0.0, "wall_s_max": 0.0, "cycles": 0, "errors": 0})
            row["wall_s"] += r["wall_s"]
            row["wall_s_max"] = max(row["wall_s_max"], r["wall_s"])
            row["cycles"] += 1
            row["errors"] += int("error" in r)
    for row in rows.values():
        row["wall_s_mean"] = row["wall_s"] / row["cycles"]
    return list(rows.values())


def _worst_metrics(cycles: list[RunState], declared: Mapping[str, tuple[Any, str]]) -> dict[str, float | None]:
    """Each metric's worst value over the cycles (largest if lower is better, smallest if higher is better,
    the last cycle's for a target figure)."""
    out: dict[str, float | None] = {}
    for name, (metric, _src) in declared.items():
        values = [v for c in cycles if (v := c.metrics.get(name)) is not None]
        if not values:
            continue
        out[name] = max(values) if metric.better == "lower" else min(values) if metric.better == "higher" \
            else values[-1]
    return out
