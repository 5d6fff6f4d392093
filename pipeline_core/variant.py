"""The earphone variant a recipe assembles: geometry shared by every stage and backend.

Lengths in millimetres, masses in grams, angles in degrees, as the names say.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from .inputfiles import FileRef
from .params import StrictModel

MeshFile = Annotated[str, FileRef("mesh")]  # a path the recipe validation checks


class HornSpec(StrictModel):
    """The horn held by the gripper: a cylinder with an irregular glue bead on its rim."""

    diameter_mm: float = Field(10.0, gt=0, le=60, description="outer diameter of the horn")
    height_mm: float = Field(4.0, gt=0, le=60, description="height of the horn along its axis")
    mass_g: float = Field(3.0, gt=0, le=500, description="mass of horn (gripper mass is the robot's payload)")
    dispensing_width_deg: float = Field(40.0, gt=0, lt=180, description="angular extent of the glue bead")


class HousingSpec(StrictModel):
    """The housing: a block with a cylindrical hole the horn goes into."""

    hole_diameter_mm: float = Field(10.1, gt=0, le=60, description="diameter of the hole")
    hole_depth_mm: float = Field(3.0, gt=0, le=60, description="depth of the hole")
    outer_size_mm: float = Field(18.0, gt=0, le=120, description="side of the housing's square footprint")
    height_mm: float = Field(6.0, gt=0, le=60, description="height of the housing")
    model_mesh: MeshFile | None = Field(
        None, description="CAD mesh (STL/OBJ/PLY, mm) for matching; generated if absent")


class Variant(StrictModel):
    """An earphone variant: which housing (side rule) and the parts' geometry."""

    name: str = Field("default", description="variant name for reports")
    side: Literal["left", "right"] = Field(
        "left", description="which housing of the brace; the dispensing must face this side (III-A-2)"
    )
    horn: HornSpec = Field(default_factory=HornSpec)
    housing: HousingSpec = Field(default_factory=HousingSpec)

    @property
    def clearance_mm(self) -> float:
        """Diametral clearance between hole and horn."""
        return self.housing.hole_diameter_mm - self.horn.diameter_mm

    @model_validator(mode="after")
    def _horn_fits(self) -> Variant:
        if self.housing.hole_diameter_mm <= self.horn.diameter_mm:
            raise ValueError(
                f"housing.hole_diameter_mm ({self.housing.hole_diameter_mm}) must exceed "
                f"horn.diameter_mm ({self.horn.diameter_mm}): the horn would not fit"
            )
        return self
