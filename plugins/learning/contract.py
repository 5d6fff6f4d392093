"""The contract of a θ regressor method: what a plugin's ``fit`` returns (:class:`Fitted`), what its
predictor offers (:class:`ThetaPredictor`) and the registered method itself (:class:`Method`).

The method registry (:mod:`.registry`), the regressor stages, the built-in methods and an outside
plugin's methods all import these from here. Light on purpose: numpy and pydantic only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel

#: stage parameters every regressor stage has; a method's training parameters may not use these names
STAGE_KEYS = ("model", "data", "models")


@dataclass
class Fitted:
    """What a method's ``fit`` returns: its method name, float arrays for the model file (``.npz``, no
    pickle), JSON-able info, and (in memory only) the objects it came from (tests and benchmarks)."""

    method: str
    arrays: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)
    sklearn: object = None


@runtime_checkable
class ThetaPredictor(Protocol):
    """What a method's ``predictor(arrays, file)`` builds: ``method`` names the method, ``predict`` maps
    wrenches (m, 6) in N and N·m to θ in degrees [0, 360) and its std in degrees (NaN where the method
    gives none), each of shape (m,)."""

    method: str

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class Method:
    """A registered θ regressor method.

    * ``params``: pydantic model of its training parameters (every field with a default);
    * ``fit(wrench (n, 6) N and N·m, theta_deg (n,), params) -> Fitted`` (its ``method`` is ``name``);
    * ``predictor(arrays, file) -> ThetaPredictor``, built from the arrays ``fit`` returned or a model
      file held (``file`` names it in errors).
    """

    name: str
    params: type[BaseModel]
    fit: Callable[..., Fitted]
    predictor: Callable[..., Any]
    description: str = ""
    provider: str = "?"
