"""The base of every params model: recipes, stages, backends, the variant."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    """Base for every recipe model: unknown keys are errors (with a "did you mean")."""

    model_config = ConfigDict(extra="forbid", validate_default=True)


__all__ = ["StrictModel"]
