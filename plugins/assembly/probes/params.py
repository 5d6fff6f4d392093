"""The ``probe:`` block of the ``six_phase`` executor (phase II's contact probing) and the params models
of the built-in probe strategies.

:class:`~earphone_plugins.parts.probe.ProbeParams` (``tilt_deg``, ``force_n``) is the contact as taught,
the very model ``pipeline teach`` nests as its own ``probe:`` block; :class:`PhaseIIProbe` adds how phase
II probes and which strategy (``mode``, a key of the probe-strategy registry) does it. Each strategy's own
parameters are the block named by its key (``probe.wobble``, ``probe.<key>`` of a plugin's strategy):
the strategies register their models (``WobbleParams``, ...) with the registry, and the executor's params
model of a plugin manager has one block per registered model (:func:`~earphone_plugins.assembly.stage.params_for`).
"""

from __future__ import annotations

from typing import Any

from pydantic import Field, model_validator

from earphone_plugins.parts.probe import ProbeParams
from pipeline_core.params import StrictModel


class WobbleParams(StrictModel):
    """``mode: wobble``: roll the horn once round its rim, position-controlled."""

    rev_s: float = Field(2.0, gt=0, le=20, description="revolutions per second of the tilt direction")
    ramp_s: float = Field(0.03, ge=0, le=1, description="time to tilt in and out")
    max_step_deg: float = Field(3.0, gt=0, le=30, description="the tilt direction turns at most this far per "
                                "control period, the support pattern's angular resolution; caps rev_s at a low "
                                "control rate (1.04 rev/s at 125 Hz)")
    overlap_deg: float = Field(30.0, ge=0, le=360, description="sweep this much past the full circle; the pattern "
                               "is read on the last full revolution, after the tilt's ramp-in")
    press_mm: float = Field(0.05, ge=0, le=0.1, description="the lowest rim point is held this far below the "
                            "phase I contact height (sets the force where the rim is supported)")
    force_max_n: float = Field(10.0, gt=0, le=50, description="above this axial force the horn gives way upwards "
                               "(admittance), whatever the position reference")
    reseat_settle_s: float = Field(0.06, ge=0, le=1, description="re-probe: force-held flat contact before the "
                                   "next wobble (the last one may have left the face)")
    start_deg: float = Field(0.0, description="tool-frame side the tilt starts towards")
    support_frac: float = Field(0.25, gt=0, lt=1, description="a sample is supported when its axial force is "
                                "above this fraction of the 98th percentile")
    smooth_deg: float = Field(10.0, ge=0, le=90, description="majority filter over the support pattern (contact "
                              "chatter at the hole's edge)")
    unsupported_frac_range: tuple[float, float] = Field(
        (0.15, 0.96), description="share of the circle over the hole for a readable pattern (a horn on the rim "
        "sees about a third to a half; nearly all of it when it is barely off the hole)")
    max_arcs: int = Field(2, ge=1, le=12, description="more separate unsupported arcs than this is no clear "
                          "pattern (re-probe)")
    regressor_window_deg: float = Field(15.0, gt=0, le=90, description="samples within this of the supported "
                                        "side φ give the regressor's wrench W_φ")


class TiltStepsParams(StrictModel):
    """``mode: tilt_steps``: tilt towards each direction in turn under force control, read the TCP's rise."""

    directions_deg: list[float] = Field(
        [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0], min_length=3, max_length=24,
        description="tool-frame sides the probes tilt down, equally spaced (0/180: about ∓y, 90/270: about ±x)")
    via_flat: bool = Field(True, description="return flat between probes (removes a bias in the sense of travel "
                           "round the rim)")
    flat_reference_each: bool = Field(
        False, description="measure each probe's rise against the flat contact just before it (soft parts that "
        "keep settling) instead of the one before the first probe")
    min_support_rise_mm: float = Field(0.03, ge=0, le=1, description="the TCP must rise this much more where the "
                                       "rim rests than where it dips, else the contact shows no side (uncertain)")


class TwoTiltParams(StrictModel):
    """``mode: two_tilt``: the paper's Fig. 5 (a), (b): at most two short tilts into point contacts P, P'
    (eq. 1-3; the steps: :mod:`earphone_plugins.assembly.probes.two_tilt`)."""

    arc_half_deg: float = Field(90.0, gt=45, lt=135, description="where the hole's edge crosses the rim, either "
                                "side of the hole's direction θ (a hole barely wider than the horn: about 90°)")
    spread_deg: float = Field(40.0, gt=0, lt=90, description="after the first tilt found one end of the supported "
                              "arc, the second tilt goes down this far past θ's estimate, towards the other end")
    min_cop_mm: float = Field(0.1, ge=0, le=5, description="the phase I centre of pressure gives the first tilt's "
                              "side when at least this far off the axis (else the tool's +x)")
    min_rim_frac: float = Field(0.6, gt=0, le=1.5, description="a point contact lies near the rim: |OP| at least "
                                "this fraction of the horn's radius, else the tilt found no point contact")
    min_swing_deg: float = Field(8.0, ge=0, le=90, description="a contact this far or more from its tilt's side "
                                 "is an end of the supported arc (the rim there was over the hole)")
    max_sink_mm: float = Field(0.1, gt=0, le=2, description="a tilt that lets the horn sink this far below its "
                               "phase I contact stops (the rim went over the hole's edge: barely off the hole); no "
                               "second tilt, the estimate is refused (fallback)")
    flat_speed_deg_s: float = Field(40.0, gt=0, le=1000, description="back flat after each tilt at this speed, "
                                    "about the measured rim contact: a rim side coming down onto the face meets "
                                    "the z admittance with an excess force of about D·r·ω (31 N at 120°/s)")
    compliant_xy: bool = Field(True, description="the tilts follow the contact across the axis (admittance on "
                               "x, y): the rim rocking onto the end of its arc is not dragged over the face")
    std_floor_deg: float = Field(4.0, ge=0, le=45, description="std of the estimate from two ends (plus "
                                 "theta_contact_floor_deg)")
    one_end_std_deg: float = Field(8.0, ge=0, le=45, description="added to the std when only one end was found "
                                   "(θ is that end less arc_half_deg, which is not measured)")


class LearnedParams(StrictModel):
    """``mode: learned``: the two tilts of ``probe.two_tilt`` through the recipe's regressor, and the
    uncertainty gate that decides when ``probe.fallback`` (the wobble) must probe again
    (:mod:`earphone_plugins.assembly.probes.learned`)."""

    regressor_std_max_deg: float = Field(25.0, gt=0, le=180, description="gate: the regressor's predictive std "
                                         "(the two tilts' predictions combined) at most this, else fall back")
    contact_agree_max_deg: float = Field(20.0, gt=0, le=180, description="gate: the regressor's θ and the "
                                         "model-free contact estimate of the two tilts agree within this, else "
                                         "fall back")
    probes_agree_max_deg: float = Field(60.0, gt=0, le=180, description="gate: the regressor's predictions for "
                                        "the two tilts agree within this, else fall back")


class PhaseIIProbe(ProbeParams):
    """Phase II's probing: the taught contact (``tilt_deg``, ``force_n``, shared with ``pipeline teach``), the
    strategy and its parameters."""

    mode: str = Field("wobble", min_length=1, description="probe strategy, a key of the registry (an unknown "
                      "key's error lists the registered ones): wobble (roll once round the rim, about 0.6 s), "
                      "tilt_steps (tilt "
                      "towards each of tilt_steps.directions_deg under force control, about 1 s), two_tilt (two "
                      "short tilts into point contact, Fig. 5 (a), (b)), learned (the two tilts through the "
                      "regressor taught with them, the gate of probe.learned deciding when fallback probes "
                      "again), or one a plugin registers")
    fallback: str | None = Field(None, description="strategy for the re-probes after a refused estimate "
                                 "(max_reprobes); default: mode again")
    tilt_speed_deg_s: float = Field(120.0, gt=0, le=1000, description="tilt speed into and out of a point contact")
    torque_point_tcp_mm: tuple[float, float, float] | None = Field(
        None, description="point (TCP frame, mm) about which the probe torque is given to the regressor; "
        "default the sensor origin, as `pipeline teach` records it on the cell")
    settle_s: float = Field(0.02, ge=0, le=1, description="settle time at each point contact before averaging")
    average_s: float = Field(0.01, ge=0.002, le=1, description="averaging window of each point-contact wrench")
    min_settle_periods: int = Field(5, ge=1, le=100, description="settle_s is at least this many control periods "
                                    "(a slow loop, 125 Hz: 40 ms; at 500 Hz settle_s's 10 periods are more)")
    min_average_periods: int = Field(3, ge=1, le=100, description="average_s is at least this many control periods "
                                     "(125 Hz: 24 ms; at 500 Hz average_s's 5 periods are more)")
    reseat_settle_s: float = Field(0.06, ge=0, le=1, description="before another strategy probes (fallback): "
                                   "force-held flat contact at the phase I force")

    @model_validator(mode="before")
    @classmethod
    def _no_options(cls, data: Any) -> Any:
        if isinstance(data, dict) and "options" in data:
            raise ValueError("probe.options: a strategy's parameters are the block named by its key, "
                             f"probe.{data.get('mode') or '<mode>'}")
        return data


__all__ = ["LearnedParams", "PhaseIIProbe", "TiltStepsParams", "TwoTiltParams", "WobbleParams"]
