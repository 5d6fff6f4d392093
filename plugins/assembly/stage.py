"""Registration of the ``six_phase`` stage, per plugin manager (light: no executor import until it runs).

The stage's params model (:func:`params_for`) knows that manager's probe strategies (the table
:data:`~.probes.registry.STRATEGIES`), so a recipe's ``probe.mode``, ``probe.fallback`` and every strategy's
block ``probe.<key>`` are checked once, at recipe validation; its factory hands the strategies to the executor.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field, ValidationError, ValidationInfo, create_model, field_validator, model_validator

from .params import SixPhaseParams
from .probes.params import PhaseIIProbe
from .probes.registry import STRATEGIES, ProbeStrategies


def params_for(strategies: ProbeStrategies) -> type[SixPhaseParams]:
    """:class:`SixPhaseParams` for the probe ``strategies`` of one plugin manager: ``probe.mode`` and
    ``probe.fallback`` must name one of them (an unknown key is an error at its own line with the closest
    key), and ``probe`` has one block per strategy with a params model, named by its key (``probe.wobble``,
    a plugin's ``probe.<key>``), checked against that model: its defaults when the recipe sets none, and a
    model without defaults must be given when ``mode`` or ``fallback`` chooses its strategy. The models keep
    their names (the recipe schema and docs are the same)."""

    def registered(cls, value, info: ValidationInfo):
        if value is None:
            return value
        try:
            return strategies.lookup(value).key
        except KeyError as exc:
            raise ValueError(str(exc)) from None

    blocks: dict[str, Any] = {}
    for key, info in strategies.items():
        if info.params is None:
            continue
        try:
            info.params()
        except ValidationError:  # a model without defaults: the block is the recipe's to give
            blocks[key] = (info.params | None, Field(None, description=info.description))
        else:
            blocks[key] = (info.params, Field(default_factory=info.params, description=info.description))

    def chosen_blocks_given(self):
        for key in {self.mode, self.fallback} - {None}:
            if key in blocks and getattr(self, key) is None:
                raise ValueError(f"probe.{key}: strategy {key!r} has parameters without defaults; set them here")
        return self

    validators: dict[str, Any] = {"registered": field_validator("mode", "fallback")(registered),
                                  "chosen_blocks_given": model_validator(mode="after")(chosen_blocks_given)}
    probe = create_model(
        "PhaseIIProbe", __base__=PhaseIIProbe, __module__=PhaseIIProbe.__module__, __doc__=PhaseIIProbe.__doc__,
        __validators__=validators, **blocks)
    field = SixPhaseParams.model_fields["probe"]
    return create_model("SixPhaseParams", __base__=SixPhaseParams, __module__=SixPhaseParams.__module__,
                        __doc__=SixPhaseParams.__doc__,
                        probe=(probe, Field(default_factory=probe, description=field.description)))


def register_six_phase(register) -> None:
    """Register ``phase_executor/six_phase`` with ``register``, with the probe strategies of its plugin
    manager (collected now: a key registered twice fails the load, naming both plugins)."""
    strategies = register.table(STRATEGIES)

    def factory(params, ctx):
        from .executor import SixPhaseExecutor

        return SixPhaseExecutor(params.with_tool(ctx.tool), ctx, strategies)

    register.stage(
        "phase_executor",
        "six_phase",
        factory=factory,
        params=params_for(strategies),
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


__all__ = ["params_for", "register_six_phase"]
