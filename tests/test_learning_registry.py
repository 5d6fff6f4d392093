"""The open registry of θ methods (hook ``pipeline_register_theta_methods``, added in ``pipeline_addhooks``):
the built-ins and the example package's ``knn_theta`` register through it; each method is a regressor stage,
a ``pipeline train --method`` and a ``pipeline evaluate --methods`` entry; duplicates and unknown names are
refused clearly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from learning_helpers import installed, method
from pydantic import BaseModel, ConfigDict

from earphone_plugins.learning.contract import Fitted
from earphone_plugins.learning.dataset import load_dataset
from earphone_plugins.learning.methods import load_predictor, predictor, save, train
from earphone_plugins.learning.registry import methods_of
from pipeline_core import hookimpl
from pipeline_core.engine import Engine
from pipeline_core.errors import PluginError, UserInputError
from pipeline_core.plugins import load_plugins
from pipeline_core.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "earphone-cell-knn" / "recipes"
TAUGHT = sorted((ROOT / "recipes" / "models" / "taught").glob("left_*.csv"))
HELDOUT = ROOT / "recipes" / "models" / "heldout" / "left_pose1_rho1.0.csv"
BUILTIN = ["svr", "gpr", "adaboost_gpr", "contact_gpr"]


def cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "pipeline_core.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})


class MeanParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    offset_deg: float = 0.0


class MeanPredictor:
    """Predicts the circular mean of the taught θ plus an offset, whatever the wrench."""

    method = "toy_mean"

    def __init__(self, arrays, file="<memory>"):
        self.theta = float(arrays["theta_deg"])

    def predict(self, wrench):
        n = len(np.atleast_2d(wrench))
        return np.full(n, self.theta % 360.0), np.full(n, 10.0)


def fit_mean(wrench, theta_deg, p: MeanParams) -> Fitted:
    m = np.rad2deg(np.angle(np.mean(np.exp(1j * np.deg2rad(theta_deg))))) + p.offset_deg
    return Fitted("toy_mean", {"theta_deg": np.array(m)}, {"n": len(theta_deg)})


class ToyPlugin:
    __provider__ = "toy-dist 9.9"

    def __init__(self, name="toy_mean"):
        self.name = name

    @hookimpl
    def pipeline_register_theta_methods(self, register):
        register.method(self.name, fit=fit_mean, predictor=MeanPredictor, params=MeanParams, description="toy")


def test_builtins_and_the_example_register_through_the_hook():
    plugins = load_plugins()
    methods = methods_of(plugins)
    assert list(methods)[:4] == BUILTIN  # the learning plugin's hookimpl is tryfirst
    assert "knn_theta" in methods and "earphone-cell-knn 0.1.0" in methods["knn_theta"].provider
    assert all(methods[n].provider == "learning (earphone-cell 0.1.0)" for n in BUILTIN)
    for name in methods:  # every method is a regressor stage of its provider
        stage = plugins.registry.stage("regressor", name)
        assert stage.provider == methods[name].provider and stage.produces == {"theta_model"}


def test_a_plugin_method_gets_a_stage_that_fits_or_loads(tmp_path):
    plugins = load_plugins(extra=[("toy", ToyPlugin())])
    m = methods_of(plugins)["toy_mean"]
    assert m.provider == "toy (toy-dist 9.9)"
    assert plugins.registry.stage("regressor", "toy_mean").provider == "toy (toy-dist 9.9)"
    ds = load_dataset(TAUGHT[0])
    fitted = train(m, ds, MeanParams(offset_deg=5.0))
    save(fitted, tmp_path / "toy.npz", MeanParams(offset_deg=5.0), ds)
    recipe = tmp_path / "r.yaml"
    for params in (f"{{data: {TAUGHT[0]}, offset_deg: 5.0}}", "{model: toy.npz}"):
        recipe.write_text(f"schema_version: 3\nname: toy\nstages:\n  - {{kind: regressor, plugin: toy_mean, "
                          f"params: {params}}}\n")
        code, report = Engine(load_recipe(recipe, plugins.registry), plugins, tmp_path / "run").run()
        assert code == 0, report
        assert report["extra"]["theta_model"]["method"] == "toy_mean"
        assert report["extra"]["theta_model"]["n_train"] == len(ds)
    theta, _ = predictor(fitted, m).predict(ds.wrench[:2])
    assert theta == pytest.approx([float(fitted.arrays["theta_deg"]) % 360.0] * 2)


def test_a_method_registered_twice_is_refused_naming_both_providers():
    with pytest.raises(PluginError) as ei:
        load_plugins(extra=[("dup", ToyPlugin("gpr"))])
    msg = str(ei.value)
    assert "theta method 'gpr' is registered twice" in msg
    assert "learning (earphone-cell 0.1.0)" in msg and "dup (toy-dist 9.9)" in msg
    with pytest.raises(PluginError) as ei:
        load_plugins(extra=[("toy", ToyPlugin()), ("toy2", ToyPlugin())])
    assert "'toy_mean' is registered twice" in str(ei.value)
    assert "toy (toy-dist 9.9)" in str(ei.value) and "toy2 (toy-dist 9.9)" in str(ei.value)


@pytest.mark.parametrize("name,params,words", [
    ("Bad-Name", MeanParams, "lower-case letters"),
    ("toy_x", dict, "pydantic BaseModel"),
    ("toy_y", type("P", (BaseModel,), {"__annotations__": {"model": str}, "model": "x"}), "clash"),
])
def test_bad_registrations_are_plugin_errors(name, params, words):
    class Bad:
        @hookimpl
        def pipeline_register_theta_methods(self, register):
            register.method(name, fit=fit_mean, predictor=MeanPredictor, params=params)

    with pytest.raises(PluginError, match=words):
        load_plugins(extra=[("bad", Bad())])


def test_train_unknown_method_exit_2_with_did_you_mean(tmp_path):
    out = tmp_path / "m.npz"
    r = cli("train", "--data", TAUGHT[0], "--method", "knn_thta", "--out", out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "unknown theta method 'knn_thta'; did you mean 'knn_theta'?" in r.stderr
    assert "installed: svr, gpr, adaboost_gpr, contact_gpr" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()
    r = cli("evaluate", "--train", TAUGHT[0], "--test", HELDOUT, "--methods", "gpr,contact_gp")
    assert r.returncode == 2 and "did you mean 'contact_gpr'?" in r.stderr, r.stderr


def test_model_file_of_an_uninstalled_method_names_the_installed_ones(tmp_path):
    ds = load_dataset(TAUGHT[0])
    fitted = train(method("gpr"), ds)
    fitted.method = "quantum_gpr"  # as if written by a plugin that is not installed here
    path = tmp_path / "q.npz"
    save(fitted, path, MeanParams(), ds)
    with pytest.raises(UserInputError) as ei:
        load_predictor(path, installed())
    issue = ei.value.issues[0]
    assert issue.path == str(path) and issue.field == "method"
    assert "unknown theta method 'quantum_gpr'" in issue.message and "knn_theta" in issue.message


def test_knn_trains_and_takes_part_in_evaluate(tmp_path):
    model = tmp_path / "knn.npz"
    r = cli("train", *[a for f in TAUGHT for a in ("--data", f)], "--method", "knn_theta", "--param", "k=3",
            "--out", model)
    assert r.returncode == 0, r.stderr
    pred = load_predictor(model, method("knn_theta"))
    assert pred.method == "knn_theta" and pred.meta["data"]["n"] == 216 and pred.meta["params"] == {"k": 3}
    js = tmp_path / "scores.json"
    r = cli("evaluate", "--train", TAUGHT[0], "--test", HELDOUT, "--methods", "knn_theta,gpr",
            "--model", f"knn_file={model}", "--json", js)
    assert r.returncode == 0, r.stderr
    scores = json.loads(js.read_text())["methods"]
    assert list(scores) == ["knn_theta", "gpr", "knn_file"]
    for name in scores:
        assert np.isfinite(scores[name]["rmse_deg"][0]) and scores[name]["rmse_deg"][0] < 30.0, scores
    # the method is real: the model file predicts the held-out set as in-process training does
    held = load_dataset(HELDOUT)
    from earphone_plugins.learning.dataset import load_datasets

    knn = method("knn_theta")
    again = predictor(train(knn, load_datasets(TAUGHT)), knn).predict(held.wrench)[0]
    np.testing.assert_allclose(pred.predict(held.wrench)[0], again)


def test_knn_recipe_runs_the_simulated_cell_end_to_end(tmp_path):
    """examples/.../left_housing_knn.yaml: recipes/left_housing.yaml with the θ stage replaced by knn_theta,
    loading a model `pipeline train --method knn_theta` wrote (here retrained into tmp_path)."""
    model = tmp_path / "knn.npz"
    assert cli("train", *[a for f in TAUGHT for a in ("--data", f)], "--method", "knn_theta",
               "--out", model).returncode == 0
    r = cli("run", EXAMPLE / "left_housing_knn.yaml", "--out", tmp_path / "run",
            "--set", f"stages.theta.params.model={model}")
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert r.returncode == 0, r.stdout + r.stderr
    assert report["success"] is True and not report["safety_events"]
    assert [s["plugin"] for s in report["stages"] if s["name"] == "theta"] == ["knn_theta"]
    assert report["extra"]["theta_model"] == {"method": "knn_theta", "model": str(model), "n_train": 216}
    assert report["metrics"]["theta_error_deg"]["value"] < 10.0
    # a model of another method in that stage: exit 2 naming the file, nothing run
    r = cli("run", EXAMPLE / "left_housing_knn.yaml", "--out", tmp_path / "run2",
            "--set", f"stages.theta.params.model={ROOT / 'recipes/models/left_contact_gpr.npz'}")
    assert r.returncode == 2 and "trained with method 'contact_gpr'" in r.stderr, r.stderr


def test_stage_params_need_exactly_one_source(tmp_path):
    plugins = load_plugins()
    recipe = tmp_path / "r.yaml"
    for params, words in (("{}", "exactly one of model"), ("{model: a.npz, data: b.csv}", "exactly one of model"),
                          ("{model: a.npz, k: 5}", "training parameter(s) k apply only with data")):
        recipe.write_text(f"schema_version: 3\nname: x\nstages:\n  - {{kind: regressor, plugin: knn_theta, "
                          f"params: {params}}}\n")
        with pytest.raises(UserInputError, match=words.replace("(", r"\(").replace(")", r"\)")):
            load_recipe(recipe, plugins.registry)
