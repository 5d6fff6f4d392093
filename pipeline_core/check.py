"""Regression expectations: compare a run report with the recipe's ``expect:`` block."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .recipe import Expect, LoadedRecipe


@dataclass(frozen=True)
class Row:
    """One expectation: what was expected, what the run gave, and whether it holds."""

    name: str
    expected: str
    got: str
    ok: bool


def _peak_force(report: dict) -> float | None:
    extra = report.get("extra", {})
    for src in (extra, extra.get("assembly") or {}):
        if isinstance(src, dict) and src.get("peak_force_n") is not None:
            return float(src["peak_force_n"])
    w = report.get("max_abs_wrench")
    return max(w[:3]) if w else None


def compare(expect: Expect, report: dict[str, Any]) -> list[Row]:
    """Every expectation of ``expect`` against ``report``; a missing figure counts as a miss."""
    rows: list[Row] = []
    extra = report.get("extra", {})

    def bound(name: str, limit: float | None, got: float | None, upper: bool = True) -> None:
        if limit is None:
            return
        op = "<=" if upper else ">="
        if got is None:
            rows.append(Row(name, f"{op} {limit:g}", "not reported", False))
            return
        ok = got <= limit if upper else got >= limit
        rows.append(Row(name, f"{op} {limit:g}", f"{got:.4g}", ok))

    if expect.success is not None:
        rows.append(Row("success", str(expect.success), str(report.get("success")),
                        report.get("success") is expect.success))
    bound("cycle_time_s", expect.cycle_time_s_max, report.get("cycle_time_s"))
    bound("theta_error_deg", expect.theta_error_deg_max, extra.get("theta_error_deg"))
    bound("peak_force_n", expect.peak_force_n_max, _peak_force(report))
    matches = extra.get("matches") or {}
    scores = [m.get("score") for m in (matches.values() if isinstance(matches, dict) else matches)
              if isinstance(m, dict) and m.get("score") is not None]
    bound("match_score", expect.match_score_min, min(scores) if scores else None, upper=False)
    rules = [ev.get("rule") for ev in report.get("safety_events", [])]
    if expect.protective_stop is not None:
        stopped = any(ev.get("stop_issued", True) for ev in report.get("safety_events", []))
        rows.append(Row("protective stop", "yes" if expect.protective_stop else "no",
                        ", ".join(map(str, rules)) or "none", stopped is expect.protective_stop))
    for rule in expect.safety_events_expected:
        rows.append(Row(f"safety event {rule}", "tripped", ", ".join(map(str, rules)) or "none", rule in rules))
    if expect.safety_events_forbidden:
        rows.append(Row("safety events", "none", ", ".join(map(str, rules)) or "none", not rules))
    return rows


def run_and_compare(loaded: LoadedRecipe, plugins, out_dir: Path, seed: int | None = None
                    ) -> tuple[int, dict, list[Row]]:
    """Run a recipe and compare; a recipe without ``expect:`` only expects success."""
    from .engine import Engine

    code, report = Engine(loaded, plugins, out_dir, seed).run()
    expect = loaded.recipe.expect or Expect(success=True)
    return code, report, compare(expect, report)


def format_rows(rows: list[Row]) -> str:
    """A plain-text table (used in pytest failure output)."""
    w = max([len(r.name) for r in rows] + [11])
    lines = [f"{'expectation':<{w}}  {'expected':<14}  {'got':<14}  result"]
    for r in rows:
        lines.append(f"{r.name:<{w}}  {r.expected:<14}  {r.got:<14}  {'ok' if r.ok else 'MISS'}")
    return "\n".join(lines)
