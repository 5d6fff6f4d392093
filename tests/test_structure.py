"""The house's structure: no import circle among the project's modules and no module over 400 lines.

Every module of ``pipeline_core/`` and ``plugins/`` (installed as ``earphone_plugins``) is parsed and every
import counted: top-level, deferred inside functions, under ``TYPE_CHECKING``; absolute and relative.
An import names the deepest project module it reaches (``from .probes import base`` is ``probes.base``,
``from .params import X`` is ``params``); the packages it passes through are not counted.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"pipeline_core": ROOT / "pipeline_core", "earphone_plugins": ROOT / "plugins"}
MAX_LINES = 400


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in PACKAGES.items():
        for f in sorted(folder.rglob("*.py")):
            parts = [pkg, *f.relative_to(folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _deepest(name: str, known: dict[str, Path]) -> str | None:
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(mod: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules ``mod`` imports anywhere in its text."""
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets: Iterable[str] = (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".")
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            hit = _deepest(t, known)
            if hit is not None and hit != mod:
                out.add(hit)
    return out


def graph(known: dict[str, Path]) -> dict[str, set[str]]:
    return {m: imports_of(m, p, known) for m, p in known.items()}


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(out)


def long_modules(known: dict[str, Path]) -> list[str]:
    return sorted(f"{p.relative_to(ROOT)}: {n} lines" for p in known.values()
                  if (n := len(p.read_text().splitlines())) > MAX_LINES)


def _core(known: dict[str, Path]) -> dict[str, Path]:
    return {m: p for m, p in known.items() if m.split(".")[0] == "pipeline_core"}


def test_the_import_reader_counts_deferred_type_checking_and_relative_imports():
    known = modules()
    edges = graph(known)
    # hookspecs imports the context only under TYPE_CHECKING; the CLI imports the engine inside a function
    assert "pipeline_core.context" in edges["pipeline_core.hookspecs"]
    assert "pipeline_core.engine" in edges["pipeline_core.cli"]
    assert "pipeline_core.errors" in edges["earphone_plugins.assembly"]  # `from pipeline_core.errors import`
    assert any(m.startswith("earphone_plugins.assembly.") for m in edges["earphone_plugins.assembly"])  # `from .x`
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_core_has_no_import_circle_no_long_module_and_imports_no_plugin():
    known = modules()
    core = _core(known)
    edges = {m: {t for t in ts if t in core} for m, ts in graph(known).items() if m in core}
    assert circles(edges) == []
    assert long_modules(core) == []
    plugin_imports = sorted(f"{m} -> {t}" for m, ts in graph(known).items() if m in core for t in ts
                            if t not in core)
    assert plugin_imports == []


def test_the_project_has_no_import_circle_and_no_module_over_400_lines():
    known = modules()
    found = circles(graph(known))
    assert found == [], "import circles:\n" + "\n".join(" <-> ".join(c) for c in found)
    assert long_modules(known) == []
