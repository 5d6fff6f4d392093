"""Recipes: YAML -> pydantic, in two phases, with every error located as PATH:LINE:COL.

Phase 1 validates the outer structure (:class:`Recipe`), phase 2 each ``params`` block
against its plugin's own model, phase 3 the stage chain (artifacts, backends, guard).
All problems are collected and raised together as one :class:`RecipeError`.
"""

from __future__ import annotations

import copy
import difflib
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any, Literal

import pluggy
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from . import PROJECT_NAME
from .errors import Issue, PluginError, RecipeError, UserInputError
from .inputfiles import file_fields, file_problem
from .limits import Seed, describe, limit, read_bounded
from .registry import Plugins, Registry, StageInfo
from .validation import issue_at as _issue_at
from .validation import issues_from_validation
from .validation import locate as _locate
from .variant import StrictModel, Variant
from .vocabulary import BACKEND_KINDS, CORE_METRICS, STAGE_KINDS, ChainKind, Metric
from .yamlpos import Mark, Path, YamlLimitError, load_with_positions, safe_load_bounded

SCHEMA_VERSION = 2
#: what changed since each older schema version, for the message that refuses it
MIGRATIONS: dict[int, str] = {
    1: "version 2 moved six_phase's and teach's probe values under `probe:` (probe_tilt_deg -> probe.tilt_deg, "
       "probe_force_n -> probe.force_n, probe_mode -> probe.mode, ...; an old key is named with its new place), "
       "moved the PLC pose handshake out of six_phase (its plc_timeout_s is the `line_publish` stage's timeout_s) "
       "and lets `expect:` bound any declared metric; move those keys, then write `schema_version: 2` "
       "(docs/recipes.md)",
}
SET_FILE = "--set"


class PluginRef(StrictModel):
    """A plugin chosen by registry key, with its parameter block."""

    plugin: str = Field(description="registry key of the plugin (see `pipeline plugins`), never an import path")
    params: dict[str, Any] = Field(default_factory=dict, description="validated against the plugin's own model")


class StageRef(PluginRef):
    kind: ChainKind = Field(description="stage kind")
    name: str | None = Field(None, description="unique name within the recipe (default: the kind)")

    @property
    def key(self) -> str:
        return self.name or self.kind


class CellSpec(StrictModel):
    """The cell's devices: each a backend plugin (simulated or hardware)."""

    robot: PluginRef | None = None
    ft_sensor: PluginRef | None = None
    line_scanner: PluginRef | None = None
    plc: PluginRef | None = None


class Expect(StrictModel):
    """What a regression recipe expects of its run (checked by `pipeline check`).

    Besides the fields below, any metric a stage or backend of the recipe declares (``pipeline plugins
    --metrics``) is bounded by ``NAME_max: X`` or ``NAME_min: X``, e.g. ``cycle_time_s_max: 6.0``,
    ``peak_force_n_max: 60``, ``match_score_min: 0.9``; a name no stage declares is refused at validation.
    """

    model_config = ConfigDict(extra="allow")

    success: bool | None = None
    protective_stop: bool | None = Field(None, description="true: the run must end in a protective stop (any rule)")
    safety_events_expected: list[str] = Field(default_factory=list, description="guard rules that must trip")
    safety_events_forbidden: bool = Field(False, description="true: any safety event fails the check")

    @model_validator(mode="after")
    def _bounds_are_numbers(self) -> Expect:
        for key, value in (self.model_extra or {}).items():
            if not key.endswith(("_max", "_min")):
                raise ValueError(f"unknown key {key!r}: expected success, protective_stop, safety_events_expected, "
                                 "safety_events_forbidden, or a metric bound NAME_max / NAME_min")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
                raise ValueError(f"{key}: a metric bound must be a number, got {value!r}")
        return self

    def bounds(self) -> list[tuple[str, str, float]]:
        """``(metric, 'max' | 'min', limit)`` for every metric bound, in the order written."""
        return [(k[:-4], k[-3:], float(v)) for k, v in (self.model_extra or {}).items()]


class Sweep(StrictModel):
    """Defaults for `pipeline sweep`: trial count, seed and the parameters to randomise."""

    trials: int = Field(100, ge=1, le=10_000_000, description="number of trials")
    seed: Seed = Field(0, description="sweep seed (0..2**32-1); trial i is seeded from (seed, i)")
    vary: dict[str, str] = Field(
        default_factory=dict,
        description="dotted.key -> distribution: uniform(lo,hi), normal(mu,sigma), choice(a,b,...), "
        "randint(lo,hi)",
    )


class LineBlock(StrictModel):
    """Line mode: a stream of braces through the cell, one run of the stage chain (a cycle) per brace,
    the backends kept up between them (docs/line.md)."""

    braces: int = Field(1, ge=1, le=1_000_000, description="braces the line brings, one cycle each")
    exchange_s: float = Field(1.0, ge=0, le=600, description="time the conveyor takes to swap braces after "
                              "the result handshake (s; the simulated line takes it in robot time, a real "
                              "line is what it is)")
    on_failure: Literal["continue", "stop"] = Field(
        "continue", description="a brace whose assembly failed: the line goes on with the next brace, or "
        "stops; a protective stop always stops the line")
    first_brace: int = Field(0, ge=0, le=1_000_000_000, description="index of the first brace (its seeded "
                             "draws); replay brace K with --set line.first_brace=K --set line.braces=1")


class Recipe(StrictModel):
    """A recipe: one earphone variant on one cell."""

    schema_version: int = Field(description=f"recipe schema version; this pipeline reads {SCHEMA_VERSION}")
    name: str = Field(description="recipe name, for reports")
    description: str = ""
    extends: str | None = Field(None, description="base recipe (path relative to this file), merged under this one")
    seed: Seed = Field(0, description="seed of every random source in the run (0..2**32-1)")
    variant: Variant = Field(default_factory=Variant)
    cell: CellSpec = Field(default_factory=CellSpec)
    guard: PluginRef | None = Field(None, description="safety guard; required whenever the cell has a robot")
    stages: list[StageRef] = Field(min_length=1, description="stages, run in order")
    expect: Expect | None = None
    sweep: Sweep | None = None
    line: LineBlock | None = Field(None, description="line mode: a stream of braces, one cycle each")


@dataclass
class LoadedRecipe:
    """A validated recipe with each plugin's parameters parsed into its own model."""

    recipe: Recipe
    path: str
    stage_params: list[BaseModel]
    backend_params: dict[str, BaseModel]
    guard_params: BaseModel | None
    raw: dict[str, Any] = field(default_factory=dict)
    #: the ``--set`` overrides it was loaded with (a replay command repeats them)
    overrides: list[str] = field(default_factory=list)
    #: every metric the run can report: name -> (Metric, who declares it: "stage KEY", "cell.KIND", "engine")
    metrics: dict[str, tuple[Metric, str]] = field(default_factory=dict)

    @property
    def recipe_dir(self) -> FsPath:
        return FsPath(self.path).resolve().parent


# --------------------------------------------------------------------------- loading


def _read(path: FsPath, issues: list[Issue]) -> tuple[Any, dict[Path, Mark]] | None:
    try:  # a regular file within limit recipe_bytes: never a device, FIFO or endless stream
        text = read_bounded(path, "recipe_bytes", what="recipe").decode("utf-8")
    except FileNotFoundError:
        issues.append(Issue(str(path), None, None, "", "file not found"))
        return None
    except UserInputError as exc:
        issues.extend(exc.issues)
        return None
    except (OSError, UnicodeDecodeError) as exc:
        issues.append(Issue(str(path), None, None, "", f"cannot read: {exc}"))
        return None
    try:
        data, pos = load_with_positions(text, str(path))
    except yaml.YAMLError as exc:
        m = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        if not isinstance(exc, YamlLimitError):
            problem = f"invalid YAML: {problem}"
        issues.append(
            Issue(str(path), m.line + 1 if m else None, m.column + 1 if m else None, "", problem)
        )
        return None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        issues.append(Issue(str(path), 1, 1, "", f"a recipe must be a mapping, got {type(data).__name__}"))
        return None
    return data, pos


def _item_key(item: Any) -> str | None:
    if isinstance(item, dict):
        k = item.get("name") or item.get("kind")
        return k if isinstance(k, str) else None
    return None


Positions = dict[Path, Mark]


def _merge(base: Any, child: Any, bpos: Positions, cpos: Positions, path: Path) -> tuple[Any, Positions]:
    """Merge ``child`` over ``base``. Mappings merge by key; lists of named stages merge by
    name (new names appended); any other list or value is replaced."""
    if isinstance(base, dict) and isinstance(child, dict):
        out = dict(base)
        pos = dict(bpos)
        for k, v in child.items():
            sub_c = {p: m for p, m in cpos.items() if p[: len(path) + 1] == path + (k,)}
            if k in base:
                sub_b = {p: m for p, m in pos.items() if p[: len(path) + 1] == path + (k,)}
                for p in sub_b:
                    pos.pop(p)
                out[k], merged = _merge(base[k], v, sub_b, sub_c, path + (k,))
                pos.update(merged)
            else:
                out[k] = v
                pos.update(sub_c)
        return out, pos
    if (
        isinstance(base, list)
        and isinstance(child, list)
        and all(_item_key(i) for i in base + child)
    ):
        items = list(base)
        pos = dict(bpos)
        index = {_item_key(i): n for n, i in enumerate(base)}
        for ci, item in enumerate(child):
            sub_c = {
                path + (0,) + p[len(path) + 1 :]: m for p, m in cpos.items() if p[: len(path) + 1] == path + (ci,)
            }
            key = _item_key(item)
            ri = index.get(key)
            if ri is None:
                ri = len(items)
                items.append(item)
                index[key] = ri
                merged_item, merged_pos = item, sub_c
            else:
                sub_b = {path + (0,) + p[len(path) + 1 :]: m for p, m in pos.items()
                         if p[: len(path) + 1] == path + (ri,)}
                for p in [p for p in pos if p[: len(path) + 1] == path + (ri,)]:
                    pos.pop(p)
                merged_item, merged_pos = _merge(items[ri], item, sub_b, sub_c, path + (0,))
                items[ri] = merged_item
            pos.update({path + (ri,) + p[len(path) + 1 :]: m for p, m in merged_pos.items()})
        located = cpos.get(path) or bpos.get(path)
        if located is not None:
            pos.setdefault(path, located)
        return items, pos
    return copy.deepcopy(child), dict(cpos)


def _load_tree(path: FsPath, issues: list[Issue],
               chain: tuple[FsPath, ...] = ()) -> tuple[dict[str, Any], Positions] | None:
    """Load ``path`` and its ``extends`` chain. Messages name files as the user wrote them;
    ``chain`` (resolved paths) detects cycles."""
    real = path.resolve()
    if real in chain:
        cycle = " -> ".join(str(p) for p in (*chain, real))
        issues.append(Issue(str(path), None, None, "extends", f"cycle in extends: {cycle}"))
        return None
    got = _read(path, issues)
    if got is None:
        return None
    data, pos = got
    ext = data.get("extends")
    if ext is None:
        return data, pos
    m = _locate(pos, ("extends",), str(path), value=True)
    if not isinstance(ext, str) or not ext:
        issues.append(Issue(str(path), m.line if m else None, m.col if m else None, "extends", "must be a file path"))
        return None
    base_path = (path.parent / ext)
    if not base_path.exists():
        issues.append(Issue(str(path), m.line if m else None, m.col if m else None, "extends",
                            f"base recipe {ext!r} not found (looked at {base_path})"))
        return None
    if not base_path.is_file():  # a FIFO, device or folder: refused before it is opened
        issues.append(Issue(str(path), m.line if m else None, m.col if m else None, "extends",
                            f"base recipe {ext!r} is not a regular file (looked at {base_path})"))
        return None
    if len(chain) >= 16:
        issues.append(Issue(str(path), m.line if m else None, m.col if m else None, "extends",
                            "extends chain longer than 16 files"))
        return None
    base = _load_tree(base_path, issues, (*chain, real))
    if base is None:
        return None
    bdata, bpos = base
    bdata = {k: v for k, v in bdata.items() if k != "extends"}
    bpos = {p: mk for p, mk in bpos.items() if not (p and p[0] == "extends")}
    merged, mpos = _merge(bdata, data, bpos, pos, ())
    return merged, mpos


def _parse_set(expr: str, data: dict[str, Any], pos: Positions, issues: list[Issue]) -> None:
    """Apply one ``dotted.key=value`` override; list items are addressed by name or index."""
    if "=" not in expr:
        issues.append(Issue(SET_FILE, None, None, expr, "expected KEY=VALUE, e.g. stages.match.params.min_score=0.8"))
        return
    key, _, raw = expr.partition("=")
    parts = key.strip().split(".")
    if not key.strip() or any(not p for p in parts):
        issues.append(Issue(SET_FILE, None, None, expr, "empty key segment in dotted key"))
        return
    if len(expr.encode("utf-8", "replace")) > limit("set_bytes"):
        issues.append(Issue(SET_FILE, None, None, key[:80],
                            f"--set is {len(expr)} characters; {describe('set_bytes')}"))
        return
    try:
        value = safe_load_bounded(raw, SET_FILE) if raw.strip() else ""
    except YamlLimitError as exc:
        issues.append(Issue(SET_FILE, None, None, key, f"value refused: {exc.problem}"))
        return
    except yaml.YAMLError as exc:
        issues.append(Issue(SET_FILE, None, None, key, f"value is not valid YAML: {exc}"))
        return
    node: Any = data
    concrete: list[Any] = []
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, dict):
            if last:
                node[part] = value
                concrete.append(part)
                break
            if part not in node:
                node[part] = {}
            concrete.append(part)
            node = node[part]
        elif isinstance(node, list):
            idx = None
            if part.isdigit():
                idx = int(part)
            else:
                for n, item in enumerate(node):
                    if _item_key(item) == part:
                        idx = n
            names = [k for k in (_item_key(it) for it in node) if k]
            if idx is None or idx >= len(node):
                hint = difflib.get_close_matches(part, names, n=1)
                msg = f"no list item {part!r} at {'.'.join(map(str, concrete)) or '<root>'}"
                if hint:
                    msg += f"; did you mean {hint[0]!r}?"
                items = ", ".join(names) or f"by index 0..{len(node) - 1}"
                issues.append(Issue(SET_FILE, None, None, key, msg + f" (items: {items})"))
                return
            concrete.append(idx)
            if last:
                node[idx] = value
                break
            node = node[idx]
        else:
            issues.append(Issue(SET_FILE, None, None, key, f"{'.'.join(map(str, concrete))} is a value, not a mapping"))
            return
    p = tuple(concrete)
    for q in [q for q in pos if q[: len(p)] == p]:
        pos.pop(q)
    pos[p] = Mark(f"{SET_FILE} {expr}", 0, 0)


def _rebase_inherited_paths(data: Any, pos: dict[Path, Mark], root: FsPath) -> None:
    """A relative file path in a plugin's ``params`` is relative to the recipe file that wrote it.

    Stages resolve relative paths against the folder of the recipe being run; a value inherited
    through ``extends`` from a base in another folder is therefore rewritten to an absolute path
    when it names a file that exists next to that base."""
    root_real = root.resolve()

    def walk(node: Any, p: Path, in_params: bool) -> None:
        items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
        for k, v in list(items):
            q = p + (k,)
            if isinstance(v, (dict, list)):
                walk(v, q, in_params or k == "params")
            elif in_params and isinstance(v, str) and v and not FsPath(v).is_absolute():
                m = pos.get(q)
                if m is None or m.file.startswith(SET_FILE) or FsPath(m.file).resolve() == root_real:
                    continue
                cand = FsPath(m.file).resolve().parent / v
                if cand.exists() and cand.resolve().parent != root_real.parent:
                    node[k] = str(cand.resolve())

    walk(data, (), False)


# --------------------------------------------------------------------------- public


def load_recipe(path: str | FsPath, registry: Registry, overrides: list[str] | None = None, *,
                check_files: bool = True) -> LoadedRecipe:
    """Load, merge (``extends``), override (``--set``) and validate a recipe. Raises RecipeError.
    ``check_files``: every input file a plugin's parameters name must exist and be readable."""
    path = FsPath(path)
    file = str(path)
    issues: list[Issue] = []
    tree = _load_tree(path, issues)
    if tree is None:
        raise RecipeError(issues)
    data, pos = tree
    _rebase_inherited_paths(data, pos, path)
    for expr in overrides or []:
        _parse_set(expr, data, pos, issues)
    if issues:
        raise RecipeError(issues)

    sv = data.get("schema_version")
    if isinstance(sv, int) and not isinstance(sv, bool) and sv != SCHEMA_VERSION:
        issues.append(_issue_at(pos, ("schema_version",), file,
                                f"schema_version {sv} is not supported; this pipeline reads {SCHEMA_VERSION}"
                                + (f": {MIGRATIONS[sv]}" if sv in MIGRATIONS else ""),
                                value=True))
        raise RecipeError(issues)

    # phase 1: outer structure
    recipe: Recipe | None = None
    try:
        recipe = Recipe.model_validate(data)
    except ValidationError as exc:
        issues += issues_from_validation(exc, Recipe, file, pos=pos)

    # phase 2: each plugin's params against its own model (also when phase 1 failed elsewhere)
    def check_params(kind: str | None, ref: Any, where: Path, is_stage: bool) -> BaseModel | None:
        if not isinstance(ref, dict) or not isinstance(ref.get("plugin"), str):
            return None
        if not isinstance(kind, str) or (is_stage and kind not in STAGE_KINDS):
            return None
        params = ref.get("params", {})
        if not isinstance(params, dict):
            return None
        try:
            info = registry.stage(kind, ref["plugin"]) if is_stage else registry.backend(kind, ref["plugin"])
        except KeyError as exc:
            issues.append(_issue_at(pos, where + ("plugin",), file, exc.args[0], value=True))
            return None
        try:
            model = info.params.model_validate(params)
        except ValidationError as exc:
            issues.extend(issues_from_validation(exc, info.params, file, prefix=where + ("params",), pos=pos))
            return None
        if isinstance(info, StageInfo) and info.check is not None:
            issues.extend(_stage_check(info, model, registry, where + ("params",), pos, file))
        return model

    stages_raw: list[Any] = data["stages"] if isinstance(data.get("stages"), list) else []
    stage_params = [check_params(s.get("kind") if isinstance(s, dict) else None, s, ("stages", i), True)
                    for i, s in enumerate(stages_raw)]
    cell_raw: dict[str, Any] = data["cell"] if isinstance(data.get("cell"), dict) else {}
    backend_params = {k: check_params(k, cell_raw.get(k), ("cell", k), False)
                      for k in BACKEND_KINDS if cell_raw.get(k)}
    guard_params = check_params("safety_guard", data.get("guard"), ("guard",), True) if data.get("guard") else None

    # phase 3: the chain and the expectations, checked before anything runs or connects
    metrics: dict[str, tuple[Metric, str]] = {}
    if recipe is not None:
        issues += _check_chain(recipe, registry, pos, file)
        metrics = declared_metrics(recipe, registry)
        issues += _check_expect(recipe, metrics, pos, file)
    if recipe is not None and check_files:
        issues += _check_files(recipe, stage_params, backend_params, guard_params, pos, file)
    if issues or recipe is None:
        raise RecipeError(issues)
    return LoadedRecipe(
        recipe=recipe,
        path=file,
        stage_params=stage_params,  # type: ignore[arg-type]  # phase 2 found no error, so none is None
        backend_params={k: v for k, v in backend_params.items() if v is not None},
        guard_params=guard_params,
        raw=data,
        overrides=list(overrides or []),
        metrics=metrics,
    )


def _stage_check(info: StageInfo, params: BaseModel, registry: Registry, where: Path, pos: Positions,
                 file: str) -> list[Issue]:
    """The issues of a stage's own ``check(params, plugins)``, located in the recipe: an issue without a
    path is about the field ``where + issue.field`` (a dotted path inside the params block)."""
    assert info.check is not None
    plugins = registry.plugins or Plugins(pluggy.PluginManager(PROJECT_NAME), registry)
    try:
        found = list(info.check(params, plugins))
    except UserInputError as exc:
        found = exc.issues
    except Exception as exc:  # a broken check is the plugin's fault, not the recipe's
        raise PluginError(f"{info.provider}: the check of stage {info.kind}/{info.name} raised "
                          f"{type(exc).__name__}: {exc}") from exc
    out: list[Issue] = []
    for issue in found:
        if not isinstance(issue, Issue):
            raise PluginError(f"{info.provider}: the check of stage {info.kind}/{info.name} returned "
                              f"{issue!r}, not an Issue")
        if issue.path:
            out.append(issue)
            continue
        sub = tuple(int(p) if p.isdigit() else p for p in issue.field.split(".") if p)
        out.append(_issue_at(pos, where + sub, file, issue.message, value=True))
    return out


def declared_metrics(recipe: Recipe, registry: Registry) -> dict[str, tuple[Metric, str]]:
    """The metrics a run of ``recipe`` can report: the engine's, each stage's, each backend's, the guard's."""
    out: dict[str, tuple[Metric, str]] = {m.name: (m, "engine") for m in CORE_METRICS}
    for kind in BACKEND_KINDS:
        ref = getattr(recipe.cell, kind)
        if ref is not None and (kind, ref.plugin) in registry.backends:
            for m in registry.backends[(kind, ref.plugin)].metrics:
                out.setdefault(m.name, (m, f"cell.{kind}"))
    refs: list[tuple[str, str, str]] = [(st.kind, st.plugin, f"stage {st.key}") for st in recipe.stages]
    if recipe.guard is not None:
        refs.append(("safety_guard", recipe.guard.plugin, "guard"))
    for kind, plugin, who in refs:
        if (kind, plugin) in registry.stages:
            for m in registry.stages[(kind, plugin)].metrics:
                out.setdefault(m.name, (m, who))
    return out


def _check_expect(recipe: Recipe, metrics: dict[str, tuple[Metric, str]], pos: Positions,
                  file: str) -> list[Issue]:
    issues: list[Issue] = []
    if recipe.expect is None:
        return issues
    for name, side, _ in recipe.expect.bounds():
        if name not in metrics:
            close = difflib.get_close_matches(name, list(metrics), n=1)
            hint = f"; did you mean {close[0] + '_' + side!r}?" if close else ""
            issues.append(_issue_at(pos, ("expect", f"{name}_{side}"), file,
                                    f"no stage or backend of this recipe declares the metric {name!r}{hint} "
                                    f"(declared: {', '.join(sorted(metrics))})"))
    return issues


def _check_chain(recipe: Recipe, registry: Registry, pos: Positions, file: str) -> list[Issue]:
    issues: list[Issue] = []
    configured = {k for k in BACKEND_KINDS if getattr(recipe.cell, k) is not None}
    if recipe.cell.robot is not None and recipe.guard is None:
        issues.append(_issue_at(pos, ("cell", "robot"), file,
                                "a recipe that drives a robot must configure a safety guard under `guard:`"))
    available: dict[str, str] = {}
    seen_names: dict[str, int] = {}
    for i, st in enumerate(recipe.stages):
        if st.key in seen_names:
            issues.append(_issue_at(pos, ("stages", i, "name"), file,
                                    f"stage name {st.key!r} is used twice (stages {seen_names[st.key]} and {i}); "
                                    "give each a unique name"))
        seen_names[st.key] = i
        try:
            info = registry.stage(st.kind, st.plugin)
        except KeyError:
            continue  # reported in phase 2
        for art in sorted(info.consumes):
            if art not in available:
                issues.append(_issue_at(pos, ("stages", i), file,
                                        f"stage {st.key!r} ({st.plugin}) consumes {art!r}, which no earlier "
                                        "stage produces"))
        for b in sorted(info.needs_backends):
            if b not in configured:
                issues.append(_issue_at(pos, ("stages", i), file,
                                        f"stage {st.key!r} ({st.plugin}) needs a {b} backend; add cell.{b}"))
        for art in info.produces:
            available[art] = st.key
    return issues


def _check_files(recipe: Recipe, stage_params: list[BaseModel | None], backend_params: dict[str, BaseModel | None],
                 guard_params: BaseModel | None, pos: dict[Path, Mark], file: str) -> list[Issue]:
    """Every input file named in the recipe (fields marked with :mod:`.inputfiles`) exists and is
    readable, relative to the recipe's folder; each problem at the value's FILE:LINE:COL."""
    base = FsPath(file).resolve().parent
    models: list[tuple[Path, BaseModel | None]] = [((), recipe)]
    models += [(("stages", i, "params"), m) for i, m in enumerate(stage_params)]
    models += [(("cell", k, "params"), m) for k, m in backend_params.items()]
    models.append((("guard", "params"), guard_params))
    issues = []
    for prefix, model in models:
        if model is None:
            continue
        for loc, value, what in file_fields(model, prefix):
            target = FsPath(value).expanduser()
            problem = file_problem(target if target.is_absolute() else base / target, what)
            if problem:
                issues.append(_issue_at(pos, loc, file, problem, value=True))
    return issues
