"""The recipe's ``tool:`` block: the tool and sensor geometry defined once, read by the executor and by
teaching; the keys that moved out of six_phase and teach are refused with their new place."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline_core.errors import RecipeError
from pipeline_core.plugins import get_plugins
from pipeline_core.recipe import load_recipe
from pipeline_core.tool import ToolSpec

ROOT = Path(__file__).resolve().parents[1]
LEFT = ROOT / "recipes" / "left_housing.yaml"


def _issues(overrides):
    with pytest.raises(RecipeError) as ei:
        load_recipe(LEFT, get_plugins().registry, overrides, check_files=False)
    return [str(i) for i in ei.value.issues]


def test_the_shipped_recipe_states_the_tool_block_and_the_stage_gets_it():
    loaded = load_recipe(LEFT, get_plugins().registry, ["tool.sensor_yaw_deg=30", "tool.mass_kg=0.4"],
                         check_files=False)
    assert loaded.recipe.tool == ToolSpec(mass_kg=0.4, sensor_yaw_deg=30.0)
    params = next(p for r, p in zip(loaded.recipe.stages, loaded.stage_params) if r.plugin == "six_phase")
    assert params.tool == ToolSpec()  # a stage's params do not hold the tool: the factory hands it over
    executor_view = params.with_tool(loaded.recipe.tool)
    assert (executor_view.sensor_yaw_deg, executor_view.tool_mass_kg) == (30.0, 0.4)


@pytest.mark.parametrize("key,new", [("tool_mass_kg", "tool.mass_kg"), ("sensor_yaw_deg", "tool.sensor_yaw_deg"),
                                     ("tool_com_sensor_mm", "tool.com_in_sensor_mm")])
def test_a_tool_key_left_in_six_phase_is_refused_with_its_place_in_the_tool_block(key, new):
    got = _issues([f"stages.assemble.params.{key}=0"])
    assert any(f"'{key}' moved to the recipe's top level: write it as {new}" in g for g in got), got


def test_the_sensor_yaw_is_bounded_for_executor_and_teaching_alike():
    got = _issues(["tool.sensor_yaw_deg=400"])
    assert any("tool.sensor_yaw_deg" in g and "less than or equal to 360" in g for g in got), got


def test_teach_reads_the_sensor_yaw_from_the_tool_block():
    from earphone_plugins.learning.cellrun import teach_params
    from pipeline_core.errors import UserInputError

    p = teach_params({"n_points": 3}).with_tool(ToolSpec(sensor_yaw_deg=-45.0))
    assert p.sensor_yaw_deg == -45.0 and p.model_copy(update={"n_points": 4}).tool.sensor_yaw_deg == -45.0
    with pytest.raises(UserInputError, match="'sensor_yaw_deg' moved to the recipe's top level: write it as "
                                             "tool.sensor_yaw_deg"):
        teach_params({"sensor_yaw_deg": 5})
    with pytest.raises(UserInputError, match="'tool_mass_kg' moved to the recipe's top level: write it as "
                                             "tool.mass_kg"):
        teach_params({"operator.tool_mass_kg": 0.3})
