"""The tool below the F/T sensor and how the sensor sits on the flange: one recipe-level ``tool:`` block.

The executor (gravity compensation, wrench frames, the regressor's θ) and teaching (the taught wrench's
frame, the operator's per-pose compensation) read these same values through the run context
(``context.tool``) or the loaded recipe (``loaded.recipe.tool``). Lengths in millimetres in the sensor
frame, masses in kilograms, angles in degrees, as the names say.
"""

from __future__ import annotations

from typing import Literal, Self

from pydantic import Field, PrivateAttr

from .params import StrictModel

Xyz = tuple[float, float, float]


class ToolSpec(StrictModel):
    """The gripper with its horn, below the F/T sensor."""

    mass_kg: float = Field(0.353, ge=0, le=5, description="mass below the sensor (gripper + horn), for the "
                           "gravity compensation")
    com_in_sensor_mm: Xyz = Field((0.0, 0.0, 30.0), description="centre of mass of the tool in the sensor frame "
                                  "(mm)")
    tcp_in_sensor_mm: Xyz = Field((0.0, 0.0, 60.0), description="TCP origin in the sensor frame (mm); torques are "
                                  "moved there")
    sensor_yaw_deg: float = Field(0.0, ge=-360, le=360, description="F/T sensor x axis from the tool x axis, about "
                                  "the tool z: wrenches, tcp_in_sensor_mm and com_in_sensor_mm are turned into the "
                                  "tool axes (as taught), the regressor's θ back")
    sensor_wrench_sign: Literal[1, -1] = Field(
        1, description="+1 if the sensor reports the wrench applied ON the tool, -1 if the one exerted BY it")


class UsesTool(StrictModel):
    """Base of a params model whose code reads the recipe's ``tool:`` block: :meth:`with_tool` gives a copy
    holding it (the stage factory or the command hands it over), :attr:`tool` reads it; its defaults until
    then. The block is no field of the model: a recipe writes it once, at its top level."""

    _tool: ToolSpec = PrivateAttr(default_factory=ToolSpec)

    def with_tool(self, tool: ToolSpec) -> Self:
        """A copy of these params holding the recipe's ``tool:`` block."""
        out = self.model_copy()
        out._tool = tool
        return out

    @property
    def tool(self) -> ToolSpec:
        return self._tool


__all__ = ["ToolSpec", "UsesTool"]
