"""A regressor stage with one model per housing side (a brace's two housings): validation names a missing
file at its key, the artifact hands each side its own predictor, and it is loaded once per run."""

from __future__ import annotations

import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pipeline_core.artifacts import theta_model_for
from pipeline_core.errors import RecipeError, StageFailed
from pipeline_core.plugins import get_plugins
from pipeline_core.recipe import load_recipe

ROOT = Path(__file__).resolve().parent.parent


def _recipe(tmp_path, models: str) -> Path:
    p = tmp_path / "sided.yaml"
    p.write_text(textwrap.dedent(f"""\
        extends: {ROOT / 'recipes' / 'left_housing.yaml'}
        schema_version: 3
        name: sided
        stages:
          - {{name: theta, params: {{model: null, models: {models}}}}}
        """))
    return p


def test_a_missing_side_model_is_named_at_its_key(tmp_path):
    models = ROOT / "recipes" / "models"
    p = _recipe(tmp_path, f"{{left: {models / 'left_phase2_gpr.npz'}, right: {tmp_path / 'nope.npz'}}}")
    with pytest.raises(RecipeError) as e:
        load_recipe(p, get_plugins().registry)
    assert "stages.3.params.models.right: model file not found" in str(e.value)
    assert "sided.yaml:5:" in str(e.value)


def test_each_side_gets_its_own_model_loaded_once(tmp_path):
    models = ROOT / "recipes" / "models"
    p = _recipe(tmp_path, f"{{left: {models / 'left_phase2_gpr.npz'}, right: {models / 'right_phase2_gpr.npz'}}}")
    loaded = load_recipe(p, get_plugins().registry)
    ref, params = next((r, m) for r, m in zip(loaded.recipe.stages, loaded.stage_params) if r.kind == "regressor")
    stage = get_plugins().registry.stage("regressor", ref.plugin).factory(params, None)
    arts: dict = {}
    ctx = SimpleNamespace(loaded=loaded, artifacts=arts, state=SimpleNamespace(extra={}))
    stage.run(ctx)
    model = arts["theta_model"]
    left, right = theta_model_for(model, "left"), theta_model_for(model, "right")
    assert left is not right
    w = np.array([[0.0, 0.0, -3.0, 0.02, -0.01, 0.0]])
    assert np.isfinite(left.predict(w)[0]).all() and np.isfinite(right.predict(w)[0]).all()
    assert ctx.state.extra["theta_model"]["models"]["right"].endswith("right_phase2_gpr.npz")
    stage.run(ctx)  # a second brace: the same predictor object, not reloaded
    assert theta_model_for(arts["theta_model"], "left") is left
    with pytest.raises(TypeError, match="theta_model_for"):
        model.predict(w)
    one = SimpleNamespace(predict=lambda w: w)
    assert theta_model_for(one, "left") is one


def test_a_side_without_a_model_fails_clearly():
    from earphone_plugins.learning.stages import SidedPredictor

    with pytest.raises(StageFailed, match="no model for the right housing"):
        SidedPredictor("contact_gpr", {"left": object()}).for_side("right")
