"""The engine: build backends, run stages in order, always shut down, write the report."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from . import __version__
from .artifacts import StageArtifacts
from .ending import Signals, describe, ending_of, make_temp, remove_stale_temps, run_end_hooks
from .errors import (
    EXIT_FAILED,
    EXIT_INFRA,
    EXIT_OK,
    ArtifactAccessError,
    InfrastructureError,
    PipelineError,
    SafetyStop,
    StageFailed,
    UserInputError,
)
from .interfaces import SafetyGuard
from .live import LiveBus
from .plugins import Plugins
from .recipe import LoadedRecipe
from .registry import StageInfo

#: 2: ``metrics`` added; ``theta_deg`` and ``max_abs_wrench`` are written by the phase executor's plugin.
#: Line runs (a ``line:`` block) add ``cycles`` (one entry per brace) and the line plugin's ``line`` object.
REPORT_SCHEMA_VERSION = 2
#: ``ending.run_end_hooks`` of the report.json written before the run-end hooks (the final one drops it)
HOOKS_UNFINISHED = "not finished: the process ended while they ran"


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``path`` via a temporary file in the same folder and ``os.replace``: never half-written. The
    temporary's name carries this process's pid: one a SIGKILL left is removed later (:mod:`.ending`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = make_temp(path)
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@dataclass
class BackendContext:
    """Handed to backend factories. ``shared`` lets several backends use one resource
    (the simulated cell's MuJoCo world); ``exit_stack`` closes what they open."""

    seed: int
    recipe_dir: Path
    variant: Any
    exit_stack: contextlib.ExitStack
    backend_params: dict[str, Any] = field(default_factory=dict)
    #: the recipe's ``line:`` block (line mode: a stream of braces), or None
    line: Any = None
    _shared: dict[str, Any] = field(default_factory=dict)

    def lookup(self, key: str) -> Any:
        """The shared resource under ``key`` if some backend created it, else None (nothing is created)."""
        return self._shared.get(key)

    def shared(self, key: str, factory: Callable[[], Any]) -> Any:
        """Return the resource under ``key``, creating it with ``factory()`` the first time.
        A resource with ``close()`` is closed when the run ends."""
        if key not in self._shared:
            obj = factory()
            if hasattr(obj, "close"):
                self.exit_stack.callback(obj.close)
            self._shared[key] = obj
        return self._shared[key]


@dataclass
class RunState:
    """What the run found, domain-free: outcome, the cycle's robot-time span, phases, safety events,
    declared metrics (``report_metric``) and each plugin's own report section (``extra``)."""

    success: bool | None = None
    failure: str | None = None
    cycle_start_s: float | None = None
    cycle_end_s: float | None = None
    phases: list[dict[str, Any]] = field(default_factory=list)
    safety_events: list[dict[str, Any]] = field(default_factory=list)
    metrics: dict[str, float | None] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    #: this cycle's stage rows (name, kind, plugin, wall_s[, error])
    stages: list[dict[str, Any]] = field(default_factory=list)
    #: the brace this cycle worked on (line mode; 0 otherwise)
    cycle_index: int = 0


@dataclass
class RunContext:
    """What a stage sees: recipe, backends, guard, artifacts, output folder, run state.

    While a stage runs, ``artifacts`` is a :class:`~pipeline_core.artifacts.StageArtifacts` view holding
    exactly what that stage declared; between stages and in hooks it is a read-only view of them all."""

    loaded: LoadedRecipe
    out_dir: Path
    seed: int
    backends: dict[str, Any]
    artifacts: Any = field(default_factory=dict)
    guard: SafetyGuard | None = None
    state: RunState = field(default_factory=RunState)
    stage: StageInfo | None = None
    #: False when no person will look at this run folder (a sweep trial whose folder is removed): hooks skip
    #: what is drawn for people (plots, report.html, recordings); report.json and the metrics are unchanged
    human_report: bool = True
    #: line mode: the brace this cycle works on (``line.first_brace`` + i); 0 without a ``line:`` block
    cycle_index: int = 0
    #: the finished cycles' states, in order (``state`` is the current one's)
    cycles: list[RunState] = field(default_factory=list)
    #: live events for watchers (:mod:`pipeline_core.live`)
    live: LiveBus = field(default_factory=LiveBus)
    #: options of the run from the command line (e.g. ``{"dashboard": "127.0.0.1:8050"}``), read-only
    run_options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def recipe(self) -> Any:
        return self.loaded.recipe

    @property
    def variant(self) -> Any:
        return self.loaded.recipe.variant

    @property
    def robot(self) -> Any:
        return self.backends.get("robot")

    @property
    def ft_sensor(self) -> Any:
        return self.backends.get("ft_sensor")

    @property
    def line_scanner(self) -> Any:
        return self.backends.get("line_scanner")

    @property
    def plc(self) -> Any:
        return self.backends.get("plc")

    def rng(self, stream: str) -> np.random.Generator:
        """A generator seeded from the run seed and ``stream``: same seed, same run."""
        digest = int.from_bytes(hashlib.blake2b(stream.encode(), digest_size=8).digest(), "little")
        return np.random.default_rng([self.seed, digest])

    def robot_time_s(self) -> float | None:
        robot = self.robot
        if robot is None:
            return None
        try:
            return float(robot.robot_time_s())
        except NotImplementedError:
            return None

    def record_phase(self, name: str, start_s: float, end_s: float, **info: Any) -> None:
        """Record a phase in robot time (seconds)."""
        self.state.phases.append({"name": name, "start_s": float(start_s), "end_s": float(end_s), **info})

    def report_metric(self, name: str, value: float | None) -> None:
        """Report a declared figure. Inside a stage the name must be one the stage declares; from a hook,
        one that a stage or backend of this recipe declares. ``None`` means "not measured"."""
        if self.stage is not None:
            allowed = {m.name for m in self.stage.metrics}
            who = f"stage {self.stage.instance_name or self.stage.name!r} ({self.stage.kind}/{self.stage.name})"
        else:
            allowed = set(self.loaded.metrics) if self.loaded is not None else set()
            who = "this recipe's stages and backends"
        if name not in allowed:
            raise ArtifactAccessError(f"metric {name!r} is not declared by {who} "
                                      f"(declared: {', '.join(sorted(allowed)) or 'none'})")
        v = None if value is None else float(value)
        self.state.metrics[name] = v if v is None or math.isfinite(v) else None


class _Silent:
    """Stands in for the plugin manager's hook relay where a tool runs stages without a run's lifecycle."""

    def __getattr__(self, name: str) -> Callable[..., None]:
        return lambda **kwargs: None


_NO_HOOKS: Any = _Silent()


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, np.generic):
        return _finite(x.item())
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    return x


class Engine:
    """Runs one loaded recipe."""

    def __init__(self, loaded: LoadedRecipe, plugins: Plugins, out_dir: Path, seed: int | None = None,
                 human_report: bool = True, run_options: Mapping[str, Any] | None = None):
        self.loaded = loaded
        self.human_report = human_report
        self.run_options = MappingProxyType(dict(run_options or {}))
        self._stage_objects: dict[str, Any] = {}
        self._during = "start (backends)"
        self.plugins = plugins
        self.out_dir = Path(out_dir)
        self.seed = loaded.recipe.seed if seed is None else seed

    def build_backends(self, stack: contextlib.ExitStack) -> dict[str, Any]:
        """Build every configured backend; each is closed by ``stack``. Public for tools
        (e.g. `pipeline teach`) that drive the cell without running the stages."""
        recipe = self.loaded.recipe
        bctx = BackendContext(self.seed, self.loaded.recipe_dir, recipe.variant, stack,
                              backend_params=dict(self.loaded.backend_params), line=recipe.line)
        backends: dict[str, Any] = {}
        for kind, params in self.loaded.backend_params.items():
            ref = getattr(recipe.cell, kind)
            info = self.plugins.registry.backend(kind, ref.plugin)
            try:
                backend = info.factory(params, bctx)
            except PipelineError:
                raise
            except OSError as exc:
                raise InfrastructureError(f"{kind} backend {ref.plugin!r} could not start: {exc}") from exc
            if hasattr(backend, "close"):
                stack.callback(backend.close)
            backends[kind] = backend
        return backends

    def run(self) -> tuple[int, dict[str, Any]]:
        """Run the recipe (one cycle, or one per brace in line mode); return (exit code, report).
        Writes ``out_dir/report.json`` atomically, however the run ends (:mod:`.ending`): a stage failure, a
        fault, any exception, SIGTERM, SIGHUP or SIGINT; not bad input found mid-run (exit 2)."""
        with Signals() as signals:
            return self._run(signals)

    def _run(self, signals: Signals) -> tuple[int, dict[str, Any]]:
        recipe = self.loaded.recipe
        hook = self.plugins.pm.hook
        ctx: RunContext | None = None
        code = EXIT_OK
        error: BaseException | None = None
        t_run = time.perf_counter()
        self._stage_objects = {}
        line = recipe.line
        first = line.first_brace if line is not None else 0
        self._during = "start (backends)"
        try:
            with contextlib.ExitStack() as stack:
                try:
                    remove_stale_temps(self.out_dir)
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(self.out_dir / "report.json")  # a previous run's: never taken for this one's
                    backends = self.build_backends(stack)
                    ctx = RunContext(self.loaded, self.out_dir, self.seed, backends, MappingProxyType({}),
                                     human_report=self.human_report, run_options=self.run_options,
                                     cycle_index=first)
                    ctx.state.cycle_index = first
                    if recipe.guard is not None:
                        ginfo = self.plugins.registry.stage("safety_guard", recipe.guard.plugin)
                        ctx.guard = ginfo.factory(self.loaded.guard_params, ctx)
                    self._during = "start (run-start hooks)"
                    hook.pipeline_run_start(context=ctx)
                    ctx.live.publish("run_start", recipe=recipe.name, braces=line.braces if line else 1)
                    for i in range(line.braces if line is not None else 1):
                        if i:
                            ctx.cycles.append(ctx.state)
                            ctx.state = RunState(cycle_index=first + i)
                            ctx.cycle_index = first + i
                        failed = self._run_cycle(ctx, line is not None)
                        if failed is not None and (isinstance(failed, SafetyStop) or line is None
                                                   or line.on_failure == "stop"):
                            raise failed
                    if ctx.state.success is None:
                        ctx.state.success = True
                    self._during = "closing the backends"
                finally:
                    signals.defer()  # closing the backends (the PLC told the job's result) is never cut short
        except StageFailed as exc:
            error, code = exc, EXIT_FAILED
            if ctx:
                ctx.state.success = False
                ctx.state.failure = exc.reason
        except SafetyStop as exc:
            error, code = exc, EXIT_FAILED
            if ctx:
                ctx.state.success = False
                ctx.state.failure = str(exc)
                if exc.event not in ctx.state.safety_events:
                    ctx.state.safety_events.append(exc.event)
        except UserInputError:
            raise  # bad input found mid-run (a data file): exit 2, no report written
        except PipelineError as exc:
            error, code = exc, exc.exit_code
        except (Exception, KeyboardInterrupt) as exc:  # noqa: BLE001 - a signal (RunInterrupted), any error: reported
            error, code = exc, EXIT_INFRA
        if ctx is not None:
            ctx.cycles.append(ctx.state)
            if any(c.success is False for c in ctx.cycles) and code == EXIT_OK:
                code = EXIT_FAILED
        report = self._report(ctx, error, time.perf_counter() - t_run)
        report["ending"] = ending_of(error, signals.first, code, self._during)
        report["failure"] = describe(report["ending"]) or report["failure"]
        if ctx is not None:
            # written before the run-end hooks too, so a SIGKILL while they draw leaves a complete report
            report["exit_code"] = report["ending"]["exit_code"]
            self._write_report({**report, "ending": {**report["ending"], "run_end_hooks": HOOKS_UNFINISHED}})
            if signals.first is not None:
                ctx.human_report = False  # stopped from outside: end now, no plots or recording
            report = self._run_end(ctx, report, signals)
        code = report["exit_code"] = report["ending"]["exit_code"]
        remove_stale_temps(self.out_dir)  # a report writer's child killed mid-write
        self._write_report(report)
        return code, report

    def _write_report(self, report: dict[str, Any]) -> None:
        write_atomic(self.out_dir / "report.json", json.dumps(_finite(report), indent=2, sort_keys=False) + "\n")

    def _run_end(self, ctx: RunContext, report: dict[str, Any], signals: Signals) -> dict[str, Any]:
        """The run-end hooks, as :func:`.ending.run_end_hooks` runs them."""
        ctx.stage = None

        def call() -> None:
            ctx.live.publish("run_end", success=report["success"], failure=report["failure"])
            self.plugins.pm.hook.pipeline_run_end(context=ctx, report=report)

        return run_end_hooks(report, signals, call)

    def _run_cycle(self, ctx: RunContext, line_mode: bool) -> StageFailed | SafetyStop | None:
        """One pass of the stage chain on ``ctx.state``, then ``pipeline_cycle_end``. In line mode a failed
        or protectively stopped cycle is recorded in its state and returned (the caller decides whether the
        line goes on); any other error propagates."""
        store: dict[str, Any] = {}
        ctx.artifacts = MappingProxyType(store)
        ctx.live.publish("cycle_start", brace=ctx.cycle_index)
        recipe = self.loaded.recipe
        try:
            for ref, params in zip(recipe.stages, self.loaded.stage_params):
                self._run_stage(ctx, ref, params, store, ctx.state.stages)
        except (StageFailed, SafetyStop) as exc:
            self._cycle_end(ctx, exc)
            if not line_mode:
                raise
            st = ctx.state
            st.success = False
            st.failure = exc.reason if isinstance(exc, StageFailed) else str(exc)
            if isinstance(exc, SafetyStop) and exc.event not in st.safety_events:
                st.safety_events.append(exc.event)
            ctx.live.publish("cycle_end", brace=ctx.cycle_index, success=False, failure=st.failure)
            return exc
        except BaseException as exc:
            self._cycle_end(ctx, exc)
            raise
        self._cycle_end(ctx, None)
        if ctx.state.success is None:
            ctx.state.success = True
        ctx.live.publish("cycle_end", brace=ctx.cycle_index, success=bool(ctx.state.success),
                         failure=ctx.state.failure)
        return None

    def run_stages(self, ctx: RunContext, kinds: Collection[str]) -> Mapping[str, Any]:
        """Run only the recipe's stages of ``kinds``, in order, on ``ctx`` (built with this engine's backends),
        each handed exactly its declared artifacts as in a run, without the run's hooks or report. For tools
        that drive the cell without a full cycle (``pipeline teach`` locating the parts). Returns the
        artifacts, read-only."""
        store: dict[str, Any] = {}
        for ref, params in zip(self.loaded.recipe.stages, self.loaded.stage_params):
            if ref.kind in kinds:
                self._run_stage(ctx, ref, params, store, [], hooks=False)
        return MappingProxyType(store)

    def _run_stage(self, ctx: RunContext, ref: Any, params: Any, store: dict[str, Any],
                   stage_rows: list[dict[str, Any]], hooks: bool = True) -> None:
        """Run one stage with exactly its declared artifacts; check it wrote every declared output."""
        hook = self.plugins.pm.hook if hooks else _NO_HOOKS
        base = self.plugins.registry.stage(ref.kind, ref.plugin)
        info = replace(base, instance_name=ref.key, instance_params=params)
        view = StageArtifacts(store, ref.key, info.consumes, info.produces)
        ctx.stage, ctx.artifacts = info, view
        self._during = f"stage {ref.key}"  # what report.json's ending names if the run ends here
        hook.pipeline_stage_start(stage=info, context=ctx)
        ctx.live.publish("stage_start", stage=ref.key, kind=ref.kind, brace=ctx.cycle_index)
        t0 = time.perf_counter()
        try:
            # built once per run: in line mode every brace reuses the stage (its models, its caches)
            stage = self._stage_objects.get(ref.key) if hooks else None
            if stage is None:
                stage = info.factory(params, ctx)
                if hooks:
                    self._stage_objects[ref.key] = stage
            stage.run(ctx)
            missing = view.missing_outputs()
            if missing:
                raise ArtifactAccessError(
                    f"stage {ref.key!r} ({ref.kind}/{ref.plugin}) returned without writing the artifact(s) it "
                    f"declares in `produces`: {', '.join(missing)}")
        except BaseException as exc:
            wall = time.perf_counter() - t0
            stage_rows.append({"name": ref.key, "kind": ref.kind, "plugin": ref.plugin,
                               "wall_s": wall, "error": f"{type(exc).__name__}: {exc}"})
            hook.pipeline_stage_error(stage=info, context=ctx, error=exc)
            raise
        finally:
            ctx.stage, ctx.artifacts = None, MappingProxyType(store)
        wall = time.perf_counter() - t0
        stage_rows.append({"name": ref.key, "kind": ref.kind, "plugin": ref.plugin, "wall_s": wall})
        hook.pipeline_stage_end(stage=info, context=ctx, wall_s=wall)

    def _cycle_end(self, ctx: RunContext, exc: BaseException | None) -> None:
        """``pipeline_cycle_end`` with the outcome so far, backends still up."""
        if exc is None:
            self._during = "the cycle-end hooks"
        if exc is None:
            success, failure = ctx.state.success is not False, ctx.state.failure
        elif isinstance(exc, StageFailed):
            success, failure = False, exc.reason
        else:
            success, failure = False, str(exc) or type(exc).__name__
        self.plugins.pm.hook.pipeline_cycle_end(context=ctx, success=success, failure=failure, error=exc)

    def _metrics(self, metrics: Mapping[str, float | None], cycle_s: float | None) -> dict[str, dict[str, Any]]:
        """Every metric the recipe declares, with its unit and direction; ``None`` where not reported."""
        values = {**metrics, "cycle_time_s": cycle_s}
        return {name: {"value": values.get(name), "unit": m.unit, "better": m.better, "source": src}
                for name, (m, src) in self.loaded.metrics.items()}

    def _report(self, ctx: RunContext | None, error: BaseException | None, wall_s: float) -> dict[str, Any]:
        st = ctx.state if ctx else RunState()
        cycles = ctx.cycles if ctx else []
        line_mode = self.loaded.recipe.line is not None
        cycle = _cycle_s(st)
        ok = bool(st.success) if error is None or isinstance(error, (StageFailed, SafetyStop)) else False
        report: dict[str, Any] = {
            "schema_version": REPORT_SCHEMA_VERSION,
            "pipeline_version": __version__,
            "recipe": self.loaded.recipe.name,
            "recipe_path": self.loaded.path,
            "seed": self.seed,
            "success": ok,
            "failure": st.failure or (f"{type(error).__name__}: {error}" if error else None),
            "cycle_time_s": cycle,
            "wall_s": wall_s,
            "stages": st.stages,
            "phases": st.phases,
            "safety_events": st.safety_events,
            "metrics": self._metrics(st.metrics, cycle),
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
        report["metrics"] = self._metrics(_worst_metrics(cycles, self.loaded.metrics), report["cycle_time_s"])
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
