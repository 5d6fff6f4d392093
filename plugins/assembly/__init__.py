"""Assembly plugin: the ``six_phase`` phase executor, phase II's probe strategies and the run's HTML report.

Hooks only; the executor is in :mod:`.executor` (registered by :mod:`.stage`), the probe strategies in
:mod:`.probes` (their contract in :mod:`.probes.contract`, their registry in :mod:`.probes.registry`, their
hook in :mod:`.hookspecs`), the report (matplotlib) in :mod:`.report`.
"""

from __future__ import annotations

from pipeline_core import hookimpl


@hookimpl
def pipeline_addhooks(pluginmanager) -> None:
    """Add ``pipeline_register_probe_strategies`` (:mod:`.hookspecs`), which fills the probe-strategy table."""
    from . import hookspecs

    pluginmanager.add_hookspecs(hookspecs)


@hookimpl
def pipeline_register_stages(register) -> None:
    """``phase_executor/six_phase``, knowing this plugin manager's probe strategies (:mod:`.stage`)."""
    from .stage import register_six_phase

    register_six_phase(register)


@hookimpl
def pipeline_register_probe_strategies(register) -> None:
    """The built-in strategies, each with its params model (the recipe's ``probe.<key>`` block), registered
    as any plugin's would be."""
    from .probes.params import LearnedParams, TiltStepsParams, TwoTiltParams, WobbleParams

    def wobble(options):
        from .probes.wobble import WobbleProbe

        return WobbleProbe(options)

    def tilt_steps(options):
        from .probes.tilt_steps import TiltStepsProbe

        return TiltStepsProbe(options)

    def two_tilt(options):
        from .probes.two_tilt import TwoTiltProbe

        return TwoTiltProbe(options)

    def learned(options):
        from .probes.learned import LearnedProbe

        return LearnedProbe(options)

    register.strategy("wobble", factory=wobble, params=WobbleParams, description="roll the horn once round its "
                      "rim, position-controlled; θ from the arc where the rim finds no support (about 0.6 s)")
    register.strategy("tilt_steps", factory=tilt_steps, params=TiltStepsParams, description="tilt towards each "
                      "of probe.tilt_steps.directions_deg under force control; θ from the rise pattern (about 1 s)")
    register.strategy("two_tilt", factory=two_tilt, params=TwoTiltParams, description="two short tilts into "
                      "point contact (paper Fig. 5 (a), (b)); θ from the contact points P, P' (eq. 1-3)")
    register.strategy("learned", factory=learned, params=LearnedParams, description="the two tilts of "
                      "probe.two_tilt through the regressor taught with them (teach --teach protocol=phase2); an "
                      "uncertain prediction (probe.learned's gate) runs probe.fallback, the wobble")


@hookimpl(trylast=True)
def pipeline_cycle_end(context, success, failure, error) -> None:
    """Line mode, after a cycle that did not stop the robot (it succeeded, or an assembly failed without a
    protective stop, e.g. an empty housing slot): the robot's move back to its wait pose near the nests,
    under the guard and not after a trip, so the next brace's pass finds the arm out of the scanner head's
    way. Last of the cycle-end hooks: the line plugin's result handshake (first) starts the conveyor's
    exchange, which this move overlaps."""
    from pipeline_core.errors import StageFailed

    if context.recipe.line is None or (error is not None and not isinstance(error, StageFailed)):
        return
    from .freemoves import return_to_wait

    return_to_wait(context)


@hookimpl
def pipeline_run_end(context, report) -> None:
    """For runs that ran the executor: the report's ``theta_deg`` (phase II's θ) and ``max_abs_wrench``
    (per axis, N and N·m), then the Rerun recording ``run.rrd`` (when rerun-sdk is installed), the plots and
    report.html (they need the wrench trace). Not the files drawn for people when none will look at them
    (``context.human_report`` false: a sweep trial whose folder is removed)."""
    asm = context.state.extra.get("assembly")
    if not isinstance(asm, dict):
        return
    report["theta_deg"] = asm.get("theta_deg")
    report["max_abs_wrench"] = asm.get("max_abs_wrench")
    if not asm.get("trace_file") or not context.human_report:
        return
    from .report import RunData, read_trace
    from .report_data import targets
    from .report_jobs import write_report_files

    report.setdefault("extra", {})
    run = RunData(context.out_dir, report, context.loaded, context.artifacts.get("scan"),
                  read_trace(context.out_dir / asm["trace_file"]), context.backends)
    limit = next((t.limit for t in targets(context.loaded).get("peak_force_n", []) if t.kind == "max"), None)
    report["extra"]["assembly_report"] = write_report_files(run, limit)  # plots and recording side by side
