"""pytest plugin (entry point ``pytest11``): regression recipes as test items.

Any ``*.yaml`` under a folder named ``regression`` is collected; each becomes one item that runs the
recipe and compares the report with its ``expect:`` block, failing with an expected-against-got
table. ``pytest recipes/regression`` works in any project that has earphone-cell installed.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest


def pytest_collect_file(parent, file_path: Path):
    if file_path.suffix in (".yaml", ".yml") and "regression" in file_path.parent.parts:
        return RecipeFile.from_parent(parent, path=file_path)
    return None


class RecipeFile(pytest.File):
    def collect(self):
        yield RecipeItem.from_parent(self, name=self.path.stem)


class RegressionMiss(Exception):
    pass


class RecipeItem(pytest.Item):
    def runtest(self) -> None:
        from .check import format_rows, run_and_compare
        from .plugins import get_plugins
        from .recipe import load_recipe

        plugins = get_plugins()
        loaded = load_recipe(self.path, plugins.registry)
        out = Path(tempfile.mkdtemp(prefix=f"regression-{self.path.stem}-"))
        code, report, rows = run_and_compare(loaded, plugins, out)
        self.user_properties.append(("report", str(out / "report.json")))
        if code not in (0, 1) or not all(r.ok for r in rows):
            head = f"exit {code}; failure: {report.get('failure')}\n" if code not in (0, 1) or report.get("failure") else ""
            raise RegressionMiss(head + format_rows(rows) + f"\nreport: {out / 'report.json'}")

    def repr_failure(self, excinfo, style=None):
        from .errors import PipelineError

        if isinstance(excinfo.value, (RegressionMiss, PipelineError)):
            return f"regression recipe {self.path}:\n{excinfo.value}"
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, 0, f"recipe: {self.path.name}"
