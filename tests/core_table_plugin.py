"""A third-party plugin as a test package writes one: it declares a table of its own (grippers, filled
through its own hook ``pipeline_register_grippers``) and a stage whose ``check`` validates the recipe's
``gripper`` against that table. A second plugin adds grippers through the hook, as an outside plugin does."""

from __future__ import annotations

import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from pipeline_core import hookimpl, hookspec
from pipeline_core.errors import Issue
from pipeline_core.tables import TableRegister, TableSpec


def pipeline_register_grippers(register: GripperRegister) -> None:
    """Call ``register.gripper(name, opening_mm=...)`` per gripper. Returns nothing."""


hookspecs = types.ModuleType("gripper_hookspecs")
hookspecs.pipeline_register_grippers = hookspec(pipeline_register_grippers)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class GripperInfo:
    name: str
    opening_mm: float
    provider: str


class GripperRegister(TableRegister[str, GripperInfo]):
    def gripper(self, name: str, *, opening_mm: float) -> None:
        self.add(name, GripperInfo(name, opening_mm, self.provider))


GRIPPERS = TableSpec("pipeline_register_grippers", "gripper", GripperRegister)


class PickParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    gripper: str = "parallel"
    part_width_mm: float = Field(8.0, gt=0)


def check_pick(params: PickParams, plugins: Any) -> list[Issue]:
    """The gripper must be registered and open wider than the part."""
    grippers = plugins.registry.table(GRIPPERS)
    if params.gripper not in grippers:
        return [Issue("", None, None, "gripper", grippers.unknown(params.gripper))]
    g = grippers[params.gripper]
    if g.opening_mm <= params.part_width_mm:
        return [Issue("", None, None, "part_width_mm", f"gripper {g.name!r} opens {g.opening_mm} mm, the part "
                      f"is {params.part_width_mm} mm wide")]
    return []


class Pick:
    def __init__(self, params: PickParams, ctx: Any):
        self.p = params

    def run(self, ctx: Any) -> None:
        ctx.state.extra["picked_with"] = self.p.gripper


class GripperPlugin:
    """Declares the gripper table and the stage that uses it; registers its own gripper like anyone."""

    def __init__(self) -> None:
        self.seen_at_registration: list[str] = []

    @hookimpl
    def pipeline_addhooks(self, pluginmanager: Any) -> None:
        pluginmanager.add_hookspecs(hookspecs)

    @hookimpl(tryfirst=True)  # its own entries first, as listed in messages
    def pipeline_register_grippers(self, register: GripperRegister) -> None:
        register.gripper("parallel", opening_mm=20.0)

    @hookimpl
    def pipeline_register_stages(self, register: Any) -> None:
        self.seen_at_registration = list(register.table(GRIPPERS))
        register.stage("phase_executor", "gripper_pick", factory=Pick, params=PickParams, check=check_pick)


class SuctionPlugin:
    """Another plugin: adds a gripper through the first plugin's hook."""

    def __init__(self, name: str = "suction", opening_mm: float = 9.0) -> None:
        self.name, self.opening_mm = name, opening_mm

    @hookimpl
    def pipeline_register_grippers(self, register: GripperRegister) -> None:
        register.gripper(self.name, opening_mm=self.opening_mm)


def plugins_for_cli(*extra: tuple[str, Any]) -> Callable[[], None]:
    """Install the gripper plugins as the process's plugin set (what entry points would do), for
    ``pipeline`` run in a subprocess."""
    from pipeline_core import plugins

    plugins._cached = plugins.load_plugins(extra=[("grippers", GripperPlugin()), ("suction", SuctionPlugin()),
                                                  *extra])
    return plugins.reset_plugins
