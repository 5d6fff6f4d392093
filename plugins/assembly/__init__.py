"""Assembly plugin: the ``six_phase`` phase executor and the run's HTML report.

Hooks only; the executor is in :mod:`.executor`, the report (matplotlib) in :mod:`.report`.
"""

from __future__ import annotations

from pipeline_core import hookimpl


@hookimpl
def pipeline_register_stages(register) -> None:
    from .params import SixPhaseParams

    def factory(params, ctx):
        from .executor import SixPhaseExecutor

        return SixPhaseExecutor(params, ctx)

    register.stage(
        "phase_executor",
        "six_phase",
        factory=factory,
        params=SixPhaseParams,
        consumes=("poses", "theta_model"),
        produces=("assembly",),
        needs_backends=("robot", "ft_sensor"),
        description="Pick per the side rule, then phases I-VI (approach, θ from the regressor, tilt δ, slide "
        "to the inside face, align, push) under admittance control and the guard; checks and reports.",
    )


@hookimpl
def pipeline_run_end(context, report) -> None:
    """Plots and report.html for runs that ran the executor (they have a wrench trace)."""
    asm = context.state.extra.get("assembly")
    if not isinstance(asm, dict) or not asm.get("trace_file"):
        return
    from .report import write_report

    report.setdefault("extra", {})
    files = write_report(context.out_dir, report, context.artifacts.get("poses"), asm.get("trace_file"))
    report["extra"]["assembly_report"] = files
