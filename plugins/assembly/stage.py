"""Registration of the ``six_phase`` stage, per plugin manager (light: no executor import until it runs).

Called from the per-manager :class:`~.probes.base.StrategiesPlugin`: the stage's params model checks
``probe.mode`` against that manager's probe strategies at recipe validation, and its factory hands them
to the executor.
"""

from __future__ import annotations

from pipeline_core.plugins import provider_label

from .params import params_for


def register_six_phase(register, pm) -> None:
    """Register ``phase_executor/six_phase`` with ``register``, its strategies those of ``pm``."""
    from .probes.base import strategies_of

    def factory(params, ctx):
        from .executor import SixPhaseExecutor

        return SixPhaseExecutor(params.with_tool(ctx.tool), ctx, strategies_of(pm))

    asked = register.provider
    register.provider = provider_label("assembly", None)  # the stage is the assembly plugin's
    try:
        register.stage(
            "phase_executor",
            "six_phase",
            factory=factory,
            params=params_for(pm),
            consumes=("poses", "theta_model"),
            produces=("assembly",),
            needs_backends=("robot", "ft_sensor"),
            metrics=[("peak_force_n", "N", "lower", "peak contact force, moving mean over peak_force_window_s "
                      "(a run stopped before the seat check: the largest |F| axis seen)"),
                     ("seated_depth_mm", "mm", "target", "depth of the horn's bottom below the hole's opening"),
                     ("axis_error_deg", "deg", "lower", "angle between the horn's and the hole's axes when seated")],
            description="Pick per the side rule (blended, time-optimal free moves), then phases I-VI (approach, θ "
            "from the regressor, tilt δ, slide to the inside face, align, push) under admittance control and the "
            "guard; checks and reports; one housing or a brace's two (sides).",
        )
    finally:
        register.provider = asked
