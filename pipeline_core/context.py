"""What stages, backends and hooks see of a run: :class:`RunContext`, :class:`RunState` and
:class:`BackendContext`. The stage contract's types, apart from the engine that drives them."""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .errors import ArtifactAccessError, SafetyStop, StageFailed
from .interfaces import SafetyGuard
from .live import LiveBus
from .recipe import LoadedRecipe
from .registry import StageInfo
from .tool import ToolSpec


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
    #: the brace this cycle works on (line mode: ``line.first_brace`` + i; 0 without a ``line:`` block)
    cycle_index: int = 0

    def record_failure(self, exc: StageFailed | SafetyStop) -> None:
        """The cycle failed with ``exc``: its reason, and a protective stop's event once in the safety events."""
        self.success = False
        self.failure = exc.reason if isinstance(exc, StageFailed) else str(exc)
        if isinstance(exc, SafetyStop) and exc.event not in self.safety_events:
            self.safety_events.append(exc.event)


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
    #: the finished cycles' states, in order (``state`` is the current one's)
    cycles: list[RunState] = field(default_factory=list)
    #: live events for watchers (:mod:`pipeline_core.live`)
    live: LiveBus = field(default_factory=LiveBus)
    #: options of the run from the command line (e.g. ``{"dashboard": "127.0.0.1:8050"}``), read-only
    run_options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def cycle_index(self) -> int:
        """The brace the current cycle works on (its state's ``cycle_index``)."""
        return self.state.cycle_index

    @property
    def recipe(self) -> Any:
        return self.loaded.recipe

    @property
    def variant(self) -> Any:
        return self.loaded.recipe.variant

    @property
    def tool(self) -> ToolSpec:
        """The recipe's ``tool:`` block: the tool below the F/T sensor and the sensor's mounting."""
        return self.loaded.recipe.tool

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
