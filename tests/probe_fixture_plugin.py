"""A plugin defined inside the test suite that adds a phase II probe strategy, ``fixed_guess``, with its own
params model, through the assembly plugin's hook, as a third-party package would. Registered through
``load_plugins(extra=[("outside", OutsidePlugin())])``."""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from earphone_plugins.assembly.probes.contract import ContactEstimate
from pipeline_core import hookimpl


class GuessParams(BaseModel):
    """``probe.fixed_guess``: the θ it answers (no default: a recipe choosing it must set one)."""

    model_config = ConfigDict(extra="forbid")
    theta_deg: float = Field(ge=0, lt=360)


class FixedGuess:
    """An outside plugin's strategy: no motion, a fixed contact estimate (the horn stays flat)."""

    def __init__(self, options: GuessParams):
        self.theta = options.theta_deg
        self.calls = 0

    def probe(self, motion, R_flat, tilt_deg, attempt) -> ContactEstimate:
        self.calls += 1
        motion.loop.hold(0.004)  # moves only through the primitives: two guarded cycles
        return ContactEstimate(self.theta, 5.0, np.full(6, np.nan), True, "guessed", {"guess_calls": self.calls})


class OutsidePlugin:
    @hookimpl
    def pipeline_register_probe_strategies(self, register):
        register.strategy("fixed_guess", factory=FixedGuess, params=GuessParams, description="a fixed θ")
