"""Parameters of the ``gige_profiler`` backend (pydantic only: imports without gi/Aravis).

Units are in the names. The device's own settings are GenICam features by name (``features:``), checked
against the device's GenICam description when the backend connects; everything else here is what the PC
needs to decode the C5's output into millimetres (Table I) and to bound every wait.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from pipeline_core.params import StrictModel

FeatureValue = bool | int | float | str

#: profiles one pass may have: every buffer of the pass is queued before the axis moves, and the decoded
#: heights and points are held in memory (20,000 x 2048 points: about 1.3 GB at most)
MAX_PROFILES = 20000

#: the simulated cell's nominal scanner mount (origin (450, 36, 106) mm in base, z looking down)
NOMINAL_T_BASE_SCANNER_MM = ((1.0, 0.0, 0.0, 450.0), (0.0, -1.0, 0.0, 36.0), (0.0, 0.0, -1.0, 106.0),
                             (0.0, 0.0, 0.0, 1.0))


class GigeProfilerParams(StrictModel):
    """An AT C5-2040CS23-100 (or any GenICam laser profiler with the same 3D output) over GigE Vision."""

    device: str | None = Field(
        None, description="the device to open: its Aravis ID (vendor-model-serial, as `arv-tool-0.8` lists it), "
        "serial number or IP address; None: the only device found")
    discovery_timeout_s: float = Field(
        1.0, gt=0, le=60, description="look for the device this long at most: a device named by IP address is "
        "asked directly and found as soon as it answers (milliseconds); otherwise one Aravis discovery pass "
        "takes about 1 s")
    features: dict[str, FeatureValue] = Field(
        default_factory=dict,
        description="GenICam features to set, in this order (e.g. CameraMode, EnableDC0/EnableDC2, "
        "ProfilesPerFrame, AoiHeight, ExposureTime, TriggerMode, AcquisitionFrameRate); each is checked "
        "against the device's description at connect: unknown name, wrong type or out of range is exit 2")
    packet_size: int | None = Field(
        None, ge=576, le=16384, description="GVSP packet size (bytes; 8000+ needs jumbo frames on the NIC); "
        "None: the largest the link passes (Aravis's packet size negotiation)")
    position_channel: Literal[0, 1, 2] = Field(2, description="data channel holding the sub-pixel peak position")
    intensity_channel: Literal[0, 1, 2] | None = Field(0, description="data channel holding the peak intensity "
                                                         "(None: not used)")
    min_intensity: int = Field(0, ge=0, le=65535, description="drop points whose intensity is below this")
    # --- scan geometry
    scan_length_mm: float = Field(72.0, gt=0, le=1000, description="axis travel of one pass")
    profile_pitch_mm: float = Field(
        0.1, gt=0, le=100, description="travel between profiles: the encoder pitch times the trigger divider "
        "(encoder trigger), or axis speed / profile rate (free run)")
    scan_speed_mm_s: float = Field(100.0, ge=0.1, le=2000, description="axis speed (the pass's nominal duration)")
    # --- sensor model (Table I) for decoding
    resolution_x_mm: float = Field(0.049, gt=0, description="column pitch at the working distance")
    resolution_z_mm: float = Field(0.00189, gt=0, description="range per position count (at the sensor's NumSubPixel)")
    working_distance_mm: float = Field(106.0, gt=0, description="range at the middle of the measuring range")
    z_range_mm: float = Field(40.0, gt=0, description="measuring range (86-126 mm at the defaults)")
    fan_apex_mm: float = Field(94.0, ge=0, description="laser fan apex behind the scanner frame (x grows with range)")
    triangulation_angle_deg: float = Field(30.0, gt=0, lt=80, description="camera axis to laser plane angle")
    camera_side: Literal[1, -1] = Field(-1, description="camera offset along the scanner's +y (1) or -y (-1)")
    T_base_scanner: tuple[tuple[float, float, float, float], ...] = Field(
        NOMINAL_T_BASE_SCANNER_MM, description="scanner frame in the robot base (4x4, mm) at axis travel 0; "
        "`pipeline calibrate-scanner` measures it")
    # --- timing (every wait is bounded)
    frame_timeout_s: float = Field(
        0.5, gt=0, le=30, description="a frame not received this long after the previous one is lost "
        "(the device is named, exit 3); must exceed the frame interval (ProfilesPerFrame / profile rate)")

    @field_validator("T_base_scanner")
    @classmethod
    def _rigid(cls, v):
        M = np.asarray(v, dtype=float)
        if M.shape != (4, 4) or not np.all(np.isfinite(M)):
            raise ValueError(f"expected a finite 4x4 matrix (mm), got shape {M.shape}")
        R = M[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0 or np.abs(M[3] - [0, 0, 0, 1]).max() > 1e-9:
            raise ValueError("not a rigid transform (rotation block orthonormal with det +1, last row 0 0 0 1)")
        return v

    @field_validator("features")
    @classmethod
    def _names(cls, v):
        for name in v:
            if not name.isidentifier():
                raise ValueError(f"{name!r} is not a GenICam feature name (letters, digits and _)")
        return v

    @model_validator(mode="after")
    def _bounded(self):
        if self.n_profiles() > MAX_PROFILES:
            raise ValueError(f"scan_length_mm / profile_pitch_mm gives {self.n_profiles()} profiles per pass, "
                             f"more than {MAX_PROFILES} (the buffers and points are held in memory)")
        return self

    def n_profiles(self) -> int:
        """Profiles of one pass: scan length / pitch, both ends included."""
        return int(np.floor(self.scan_length_mm / self.profile_pitch_mm + 1e-9)) + 1
