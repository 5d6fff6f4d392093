"""Typed artifacts passed between stages, by name.

A stage declares the names it consumes and produces; the engine checks the chain before
anything connects. The vocabulary lives here so a typo is caught at validation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .interfaces import ScanResult

#: name -> what it carries. Backends are available to every stage and are not artifacts.
ARTIFACTS: dict[str, str] = {
    "scan": "ScanResult: points in the scanner frame and T_base_scanner",
    "poses": "PartPoses: matched 4x4 poses in the robot base frame, with scores",
    "theta_model": "ThetaPredictor: wrench -> corrective angle theta (deg) with its std",
    "assembly": "AssemblyResult: outcome of the six-phase insertion",
    "job": "int: the line's job id from the PLC handshake",
}


@dataclass
class Match:
    """One matched instance. ``T_base_part`` maps part-model coordinates (mm) to the base frame (mm)."""

    label: str
    T_base_part: np.ndarray
    score: float
    meta: dict = field(default_factory=dict)


@dataclass
class PartPoses:
    """Matcher output. ``matches`` keyed by label (``left_housing``, ``right_housing``, ``horn``)."""

    matches: dict[str, Match]
    horn_dispensing_deg: float | None = None
    gripper_rotation_deg: float | None = None


class ThetaPredictor(Protocol):
    """Phase II's admittance block: contact wrenches -> corrective angle."""

    method: str

    def predict(self, wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``wrench`` (n, 6) N and N·m -> (theta_deg (n,), std_deg (n,)); std is NaN if unknown."""
        ...


@dataclass
class AssemblyResult:
    success: bool
    reason: str = ""
    theta_deg: float | None = None
    seated_depth_mm: float | None = None
    axis_error_deg: float | None = None
    peak_force_n: float | None = None
    meta: dict = field(default_factory=dict)


__all__ = ["ARTIFACTS", "AssemblyResult", "Match", "PartPoses", "ScanResult", "ThetaPredictor"]
