"""A third-party θ method (the test package ``theta_plugin``: hooks in its ``__init__``, the work in its
``method`` module, as examples/earphone-cell-knn is laid out) registers, validates, trains, loads and runs
exactly as a built-in method does: the same stage shape, the same recipe errors at the same places, the
same model-file checks."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import theta_plugin

from earphone_plugins.learning.contract import Method
from earphone_plugins.learning.dataset import load_dataset
from earphone_plugins.learning.methods import load_predictor, parse_params, predictor, save, train
from earphone_plugins.learning.registry import methods_of
from earphone_plugins.learning.stages import RegressorParams
from pipeline_core.engine import Engine
from pipeline_core.errors import UserInputError
from pipeline_core.plugins import load_plugins
from pipeline_core.recipe import SCHEMA_VERSION, load_recipe

ROOT = Path(__file__).resolve().parents[1]
TAUGHT = ROOT / "recipes" / "models" / "taught" / "left_pose0_rho0.6.csv"
BUILTIN, THIRD = "gpr", "binned_theta"


@pytest.fixture(scope="module")
def plugins():
    return load_plugins(extra=[("thirdparty", theta_plugin)])


def test_it_registers_as_the_builtins_do(plugins):
    methods = methods_of(plugins)
    third, builtin = methods[THIRD], methods[BUILTIN]
    assert isinstance(third, Method) and third.provider == "thirdparty (theta-plugin 1.0)"
    assert list(methods).index(THIRD) > list(methods).index(BUILTIN)  # the built-ins are listed first
    s_third, s_builtin = (plugins.registry.stage("regressor", n) for n in (THIRD, BUILTIN))
    assert s_third.provider == third.provider and s_builtin.provider == builtin.provider
    for field in ("kind", "consumes", "produces", "needs_backends", "metrics"):
        assert getattr(s_third, field) == getattr(s_builtin, field), field
    for stage, m in ((s_third, third), (s_builtin, builtin)):
        assert issubclass(stage.params, RegressorParams) and issubclass(stage.params, m.params)
        assert stage.description == m.description
    assert methods_of(load_plugins()).get(THIRD) is None  # another plugin manager never sees it


def _issues(plugins, tmp_path: Path, plugin: str, params: str) -> list:
    recipe = tmp_path / f"{plugin}.yaml"
    recipe.write_text(f"schema_version: {SCHEMA_VERSION}\nname: x\nstages:\n  - {{kind: regressor, plugin: {plugin}, "
                      f"params: {params}}}\n")
    with pytest.raises(UserInputError) as ei:
        load_recipe(recipe, plugins.registry, check_files=False)
    return [(Path(i.path).name, i.line, i.field, i.message) for i in ei.value.issues]


@pytest.mark.parametrize("builtin,third,field,message", [
    (("{data: a.csv, n_restarts: -1}", "n_restarts"), ("{data: a.csv, bins: 1}", "bins"), "stages.0.params.{key}",
     r"^Input should be greater than or equal to \d+ \(got -?\d+\)$"),
    (("{data: a.csv, n_restart: 2}", "n_restart"), ("{data: a.csv, bin: 2}", "bin"), "stages.0.params.{key}",
     r"^unknown key '{key}'; did you mean '{key}s'\?$"),
    (("{model: a.npz, n_restarts: 2}", "n_restarts"), ("{model: a.npz, bins: 3}", "bins"), "stages.0.params",
     r"^Value error, training parameter\(s\) {key} apply only with data: \(a model file carries the parameters "
     r"it was trained with\)$"),
    (("{}", ""), ("{}", ""), "stages.0.params", r"^Value error, give exactly one of model: "),
])
def test_its_recipe_errors_are_the_builtins(plugins, tmp_path, builtin, third, field, message):
    """The same error, located at the same line and field, naming the method's own key."""
    for plugin, (params, key) in ((BUILTIN, builtin), (THIRD, third)):
        (issue,) = _issues(plugins, tmp_path, plugin, params)
        assert issue[:3] == (f"{plugin}.yaml", 4, field.format(key=key)), issue
        assert re.search(message.format(key=key), issue[3]), issue


def test_its_training_parameters_are_checked_as_the_builtins(plugins):
    methods = methods_of(plugins)
    for name, bad in ((BUILTIN, {"n_restarts": 99}), (THIRD, {"bins": 999})):
        with pytest.raises(UserInputError) as ei:
            parse_params(methods[name], bad, f"--param {name}")
        (issue,) = ei.value.issues
        assert issue.path == f"--param {name}" and issue.field == next(iter(bad))
    with pytest.raises(UserInputError, match=r"unknown theta method 'binned_thet'; did you mean 'binned_theta'\?"):
        methods.require("binned_thet", "--method")


def test_it_trains_saves_loads_and_runs_as_the_builtins(plugins, tmp_path):
    methods = methods_of(plugins)
    ds = load_dataset(TAUGHT)
    files = {}
    for name in (BUILTIN, THIRD):
        m = methods[name]
        fitted = train(m, ds)
        files[name] = tmp_path / f"{name}.npz"
        save(fitted, files[name], m.params(), ds)
        loaded = load_predictor(files[name], methods)  # the file names its method
        assert loaded.method == name and loaded.meta["data"]["n"] == len(ds)
        theta, std = loaded.predict(ds.wrench)
        np.testing.assert_allclose(theta, predictor(fitted, m).predict(ds.wrench)[0])
        assert theta.shape == std.shape == (len(ds),) and np.all((theta >= 0) & (theta < 360))
    third = predictor(train(methods[THIRD], ds, parse_params(methods[THIRD], {"bins": 36})), methods[THIRD])
    assert np.mean(np.abs((third.predict(ds.wrench)[0] - ds.theta_deg + 180) % 360 - 180)) < 30.0  # it learns
    for name, other in ((BUILTIN, THIRD), (THIRD, BUILTIN)):  # a file of another method is refused alike
        with pytest.raises(UserInputError, match=f"trained with method '{other}'"):
            load_predictor(files[other], methods[name])
    recipe = tmp_path / "r.yaml"
    for name in (BUILTIN, THIRD):
        for params in (f"{{data: {TAUGHT}}}", f"{{model: {name}.npz}}"):
            recipe.write_text(f"schema_version: {SCHEMA_VERSION}\nname: x\nstages:\n"
                              f"  - {{kind: regressor, plugin: {name}, params: {params}}}\n")
            code, report = Engine(load_recipe(recipe, plugins.registry), plugins, tmp_path / "run").run()
            assert code == 0, report
            assert report["extra"]["theta_model"]["method"] == name
            assert report["extra"]["theta_model"]["n_train"] == len(ds)
