"""Shared shape of benchmark figures: each measured figure stands beside a baseline measured in the
same process, with the ratio. Benchmarks are not timed tests: they print, they do not assert."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass
class Figure:
    area: str
    name: str
    value: float | None
    unit: str
    baseline_name: str = ""
    baseline_value: float | None = None
    better: str = "lower"  # "lower" (times, errors) or "higher" (rates)
    target: str = ""

    @property
    def gain(self) -> float | None:
        """How many times better than the baseline (> 1 is better)."""
        if self.value in (None, 0) or self.baseline_value in (None, 0):
            return None
        return self.baseline_value / self.value if self.better == "lower" else self.value / self.baseline_value


def print_table(figs: list[Figure], title: str = "benchmarks") -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title)
    for col in ("area", "figure", "value", "baseline", "baseline value", "gain ×", "target"):
        t.add_column(col, justify="right" if "value" in col or col == "gain ×" else "left")
    fmt = (lambda v: "-" if v is None else f"{v:.4g}")
    for f in figs:
        t.add_row(f.area, f.name, f"{fmt(f.value)} {f.unit}", f.baseline_name, f"{fmt(f.baseline_value)} {f.unit}",
                  fmt(f.gain), f.target)
    console = Console(soft_wrap=True)
    if not console.is_terminal:
        console = Console(soft_wrap=True, width=220)  # piped into a file: do not fold the table
    console.print(t)


def write_json(figs: list[Figure], path: str | Path) -> None:
    from pipeline_core.files import write_atomic

    write_atomic(Path(path), json.dumps([asdict(f) | {"gain": f.gain} for f in figs], indent=2) + "\n")
