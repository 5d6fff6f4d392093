"""Safety guard plugin: registers the ``wrench_guard`` safety_guard stage.

The guard itself lives in :mod:`earphone_plugins.safety.guard` (numpy only).
"""

from __future__ import annotations

from pipeline_core import hookimpl


@hookimpl
def pipeline_register_stages(register) -> None:
    from .guard import GuardParams, build_guard

    register.stage(
        "safety_guard",
        "wrench_guard",
        factory=build_guard,
        params=GuardParams,
        needs_backends=("robot", "ft_sensor"),
        description="Per-cycle wrench guard: per-axis limits, sensor rating/overload, force rate, stale or "
        "non-finite samples, sensor status, lost backend; trips a protective stop in the same cycle.",
    )
